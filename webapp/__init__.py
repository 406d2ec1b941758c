"""The browser app of taichi-sail: ``taichi-sail ui`` serves a page to set up a boat
(side and front views), sail it live on a top view, and run a small ensemble.

``server.create_app`` builds the Starlette app; ``sim`` keeps every Taichi call on one thread;
``validate`` checks what the page sends. The drawings come from ``taichi_sail.render.views``.
"""

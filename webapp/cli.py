"""``taichi-sail ui``: the browser app (Starlette and uvicorn on 127.0.0.1:8000 by default)."""

from __future__ import annotations

import socket
import sys

from taichi_sail.cli.common import UsageError, integer


def register(sub) -> None:
    p = sub.add_parser("ui", help="the browser app: set up, sail and compare boats",
                       description="Serve the browser app: boat set-up with side and front views, a live "
                                   "top view of one boat (Taichi engine), manual or autopilot control, and a "
                                   "small ensemble. Each browser tab sails its own boat.")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    p.add_argument("--port", type=integer, default=8000, help="TCP port (default 8000; 0 picks a free one)")
    p.add_argument("--arch", choices=("cpu", "cuda", "vulkan"), default="cpu",
                   help="Taichi backend (default cpu; an absent one is an error, exit 2)")
    p.add_argument("--precision", choices=("f64", "f32"), default="f64", help="Taichi float width (default f64)")
    p.add_argument("--log-level", default="warning", choices=("critical", "error", "warning", "info", "debug"),
                   help="uvicorn log level (default warning)")
    p.set_defaults(func=run)


def _bind(host: str, port: int) -> socket.socket:
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
    except OSError as exc:
        sock.close()
        raise UsageError(f"--host/--port: cannot listen on {host}:{port} ({exc.strerror})") from None
    sock.listen(128)
    return sock


def run(args) -> int:
    if not (0 <= args.port <= 65535):
        raise UsageError(f"--port: {args.port} is not accepted; expected an integer in [0, 65535]")
    import uvicorn

    from .server import create_app
    from .sim import SimThread

    sock = _bind(args.host, args.port)
    sim = SimThread(args.arch, args.precision)
    try:
        sim.start_blocking()  # Taichi up and the kernel compiled before the URL is printed
    except BaseException:
        sim.shutdown()
        sock.close()
        raise
    host, port = sock.getsockname()[:2]
    shown = f"[{host}]" if ":" in host else host
    print(f"taichi-sail ui: serving on http://{shown}:{port}/ (Ctrl-C to stop)", flush=True)
    config = uvicorn.Config(create_app(sim=sim), log_level=args.log_level, ws="auto",
                            lifespan="on")
    server = uvicorn.Server(config)
    try:
        server.run(sockets=[sock])
    except KeyboardInterrupt:
        pass
    finally:
        sock.close()
    if not server.started:
        print("taichi-sail ui: the server did not start", file=sys.stderr)
        return 1
    return 0

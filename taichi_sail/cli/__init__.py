"""The ``taichi-sail`` command line. ``common`` holds the option helpers that the plug-in
subcommands (bridge, estimation, the browser app) share; nothing else imports this package."""

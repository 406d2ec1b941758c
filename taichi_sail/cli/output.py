"""Output helpers: nothing half-written is ever left looking complete."""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

from taichi_sail.cli.common import UsageError


@contextlib.contextmanager
def atomic_text(path: str | os.PathLike, newline: str = ""):
    """Open a temporary file beside ``path`` for writing; rename it onto ``path`` only on success."""
    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise UsageError(f"--out: directory {str(parent)!r} does not exist")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=parent)
    except OSError as exc:
        raise UsageError(f"--out: cannot write in {str(parent)!r} ({exc.strerror})") from None
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; a result file is an ordinary file
        with os.fdopen(fd, "w", newline=newline) as fh:
            yield fh
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def prepare_out_dir(path: str | os.PathLike) -> Path:
    """Create (or accept) an output directory and check it is writable; UsageError otherwise."""
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"--out: cannot create directory {str(path)!r} ({exc.strerror})") from None
    if not path.is_dir() or not os.access(path, os.W_OK | os.X_OK):
        raise UsageError(f"--out: directory {str(path)!r} is not writable")
    return path

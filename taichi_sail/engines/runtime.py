"""The one place that initialises Taichi (never at import).

``init(arch, precision)`` is called by the command line, the servers and a pytest fixture.
Calling it again with the same settings does nothing; with other settings it resets
Taichi, which invalidates every engine made before (they check ``generation``).
"""

from __future__ import annotations

import contextlib
import os
import sys

from taichi_sail.errors import ArchUnavailableError, ParameterError

ARCHS = ("cpu", "cuda", "vulkan")
PRECISIONS = ("f64", "f32")

_current: dict | None = None
generation = 0
"""Increments on every (re)initialisation; engines remember the one they were built in."""


@contextlib.contextmanager
def stdout_to_stderr():
    """Send file descriptor 1 to 2 for the duration: Taichi's banner and its
    'Starting on arch=...' line are written to fd 1 by C++ and must not mix with data."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        os.dup2(2, 1)
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


def current() -> dict | None:
    """The settings Taichi was initialised with, or None."""
    return None if _current is None else dict(_current)


def init(arch: str = "cpu", precision: str = "f64", fallback_to_cpu: bool = False,
         cpu_threads: int | None = None) -> dict:
    """Initialise Taichi for ``arch`` ('cpu', 'cuda', 'vulkan') and ``precision`` ('f64', 'f32').

    An arch that is absent raises ``ArchUnavailableError``, unless ``fallback_to_cpu`` is
    set, in which case a message goes to stderr and the CPU is used.
    Returns the settings in force: {'arch', 'precision'}.
    """
    global _current, generation
    if arch not in ARCHS:
        raise ParameterError("arch", arch, "one of " + ", ".join(ARCHS))
    if precision not in PRECISIONS:
        raise ParameterError("precision", precision, "one of " + ", ".join(PRECISIONS))
    wanted = {"arch": arch, "precision": precision}
    if _current is not None and (_current == wanted or _current.get("requested") == wanted):
        return current()
    os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "0")
    with stdout_to_stderr():
        import taichi as ti

        fp = ti.f64 if precision == "f64" else ti.f32
        # fast_math off: the kernels test for non-finite states and must see IEEE semantics
        kwargs = dict(default_fp=fp, default_ip=ti.i32, log_level=ti.WARN, offline_cache=True, fast_math=False)
        if cpu_threads is not None:
            kwargs["cpu_max_num_threads"] = cpu_threads
        target = {"cpu": ti.cpu, "cuda": ti.cuda, "vulkan": ti.vulkan}[arch]
        if arch != "cpu" and not _arch_available(ti, target):
            if not fallback_to_cpu:
                raise ArchUnavailableError(
                    f"arch {arch!r} is not available on this machine (Taichi found no {arch} device); "
                    "use --arch cpu, or ask for the fallback explicitly")
            print(f"taichi-sail: arch {arch!r} is not available; falling back to cpu", file=sys.stderr)
            target, arch = ti.cpu, "cpu"
        if _current is not None:
            ti.reset()  # only once the new settings are known to be usable
        ti.init(arch=target, **kwargs)
        actual = ti.lang.impl.current_cfg().arch
        if arch != "cpu" and actual == ti.cpu:
            if not fallback_to_cpu:
                ti.reset()
                raise ArchUnavailableError(f"arch {wanted['arch']!r} could not be started; use --arch cpu")
            print(f"taichi-sail: arch {wanted['arch']!r} could not be started; using cpu", file=sys.stderr)
            arch = "cpu"
    _current = {"arch": arch, "precision": precision, "requested": wanted}
    generation += 1
    return current()


def _arch_available(ti, target) -> bool:
    """Ask Taichi's C++ core whether a backend is compiled in and has a device,
    without ti.init(arch=ti.gpu), which has crashed processes on GPU-less machines."""
    try:
        from taichi._lib import core as _ti_core
    except ImportError:
        return False
    if target == ti.cuda:
        return bool(_ti_core.with_cuda()) and _has_nvidia_device()
    if target == ti.vulkan:
        return bool(_ti_core.with_vulkan()) and _has_vulkan_loader()
    return True


def _has_nvidia_device() -> bool:
    import ctypes.util
    return ctypes.util.find_library("cuda") is not None or os.path.exists("/dev/nvidia0")


def _has_vulkan_loader() -> bool:
    import ctypes.util
    return ctypes.util.find_library("vulkan") is not None


def ensure(arch: str = "cpu", precision: str = "f64") -> dict:
    """Initialise with these settings unless Taichi already runs with some settings."""
    if _current is None:
        return init(arch, precision)
    return current()

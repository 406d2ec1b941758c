"""The one place that initialises Taichi (never at import).

``init(arch, precision)`` is called by the command line, the servers and a pytest fixture.
Calling it again with the same settings does nothing; with other settings it resets
Taichi, which invalidates every engine made before (they check ``generation``).
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator
from typing import Any

from taichi_sail.engines import devices
from taichi_sail.errors import ArchUnavailableError, ParameterError

ARCHS = ("cpu", "cuda", "vulkan", "metal", "gpu")
"""Taichi backends by name; 'gpu' is the first of GPU_ORDER present (Taichi's own order)."""
GPU_ORDER = ("cuda", "metal", "vulkan")
PRECISIONS = ("f64", "f32")
F64_ARCHS = ("cpu", "cuda")
"""Backends with 64-bit sin, cos, exp, log and atan2. Vulkan's SPIR-V (GLSL.std.450) has 64-bit arithmetic and
sqrt but none of those; Metal has no 64-bit floats at all. The kernels need them, so f64 runs on these only."""
CPU_BLOCK_BOATS = 8
"""Boats per block of a parallel loop on the CPU: small enough that a launch of 16 boats uses two cores, large
enough that a 100,000-boat launch of one step is as fast as with Taichi's own 512 (docs/scale.md)."""

_current: dict[str, Any] | None = None
generation = 0
"""Increments on every (re)initialisation; engines remember the one they were built in."""


@contextlib.contextmanager
def stdout_to_stderr() -> Iterator[None]:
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


def current() -> dict[str, Any] | None:
    """The settings Taichi was initialised with, or None."""
    return None if _current is None else dict(_current)


def init(arch: str = "cpu", precision: str = "f64", fallback_to_cpu: bool = False,
         cpu_threads: int | None = None) -> dict[str, Any]:
    """Initialise Taichi for ``arch`` (one of ``ARCHS``) and ``precision`` ('f64', 'f32').

    An arch that is absent raises ``ArchUnavailableError``, unless ``fallback_to_cpu`` is set, in which case a
    message goes to stderr and the CPU is used. f64 on a backend without 64-bit transcendentals (``F64_ARCHS``)
    raises ``ArchUnavailableError`` naming what works, before Taichi starts.
    Returns the settings in force: {'arch', 'precision', 'device', 'requested'}.
    """
    global _current, generation
    if arch not in ARCHS:
        raise ParameterError("arch", arch, "one of " + ", ".join(ARCHS))
    if precision not in PRECISIONS:
        raise ParameterError("precision", precision, "one of " + ", ".join(PRECISIONS))
    wanted = {"arch": arch, "precision": precision}
    if _current is not None and (_current["requested"] == wanted or
                                 {k: _current[k] for k in ("arch", "precision")} == wanted):
        return dict(_current)
    chosen, device = resolve(arch)
    if chosen is None:
        if not fallback_to_cpu:
            raise ArchUnavailableError(
                f"arch {arch!r} is not available on this machine ({device}); use --arch cpu, or ask for the "
                "fallback explicitly (--fallback-to-cpu)")
        print(f"taichi-sail: arch {arch!r} is not available ({device}); falling back to cpu", file=sys.stderr)
        chosen, device = "cpu", devices.cpu_name()
    if precision == "f64" and chosen not in F64_ARCHS:
        what = "has no 64-bit floating point" if chosen == "metal" else \
            "has no 64-bit sin, cos, exp or log (SPIR-V)"
        picked = f" ('{arch}' picked {chosen})" if arch != chosen else ""
        raise ArchUnavailableError(
            f"--precision f64 does not run on arch {chosen!r}{picked}: {chosen} {what}; use --precision f32 "
            f"there, or --arch {' or '.join(F64_ARCHS)} for f64")
    with stdout_to_stderr():
        import taichi as ti

        fp = ti.f64 if precision == "f64" else ti.f32
        # fast_math off: the kernels test for non-finite states and must see IEEE semantics. Taichi's advanced
        # optimisation passes cost most of the first launch's compile and gain the kernels nothing measurable, on
        # the CPU and on Vulkan, with the same numbers bit for bit (docs/scale.md, "Compile time")
        kwargs = dict(default_fp=fp, default_ip=ti.i32, log_level=ti.WARN, offline_cache=True, fast_math=False,
                      advanced_optimization=False)
        if chosen == "cpu":
            # Taichi's CPU backend otherwise cuts a parallel loop into one block per thread of at least 512
            # boats, so that a launch of fewer than 1,024 boats (most of a polar's) runs on one core; blocks of
            # CPU_BLOCK_BOATS instead (docs/scale.md, "Threads on the CPU")
            kwargs.update(make_cpu_multithreading_loop=False, default_cpu_block_dim=CPU_BLOCK_BOATS)
        if cpu_threads is not None:
            kwargs["cpu_max_num_threads"] = cpu_threads
        if _current is not None:
            ti.reset()  # only once the new settings are known to be usable
        ti.init(arch=getattr(ti, chosen), **kwargs)
        actual = ti.lang.impl.current_cfg().arch
        if chosen != "cpu" and actual == ti.cpu:
            if not fallback_to_cpu:
                ti.reset()
                _current = None
                raise ArchUnavailableError(f"arch {arch!r} could not be started ({device}); use --arch cpu")
            print(f"taichi-sail: arch {arch!r} could not be started; using cpu", file=sys.stderr)
            chosen, device = "cpu", devices.cpu_name()
    _current = {"arch": chosen, "precision": precision, "device": device, "requested": wanted}
    generation += 1
    return dict(_current)


def resolve(arch: str) -> tuple[str | None, str]:
    """(the backend ``arch`` runs on, its device's name), or (None, why not) when it has no device here."""
    if arch == "gpu":
        reasons = []
        for candidate in GPU_ORDER:
            chosen, device = resolve(candidate)
            if chosen is not None:
                return chosen, device
            reasons.append(device)
        return None, "; ".join(reasons)
    if arch == "cpu":
        return "cpu", devices.cpu_name()
    try:
        from taichi._lib import core as _ti_core
    except ImportError:
        return None, "taichi is not installed"
    if arch == "cuda":
        # the driver first: Taichi's own check warns on stderr where there is none
        name = devices.cuda_device_name()
        if name and not _ti_core.with_cuda():
            return None, "this taichi is built without CUDA"
        return ("cuda", name) if name else (None, "no CUDA driver or device")
    if arch == "vulkan":
        found = devices.vulkan_devices() if _ti_core.with_vulkan() else []
        if not found:
            return None, "no Vulkan driver or device (Debian: mesa-vulkan-drivers gives lavapipe on the CPU)"
        return "vulkan", f"{found[0]['name']} ({found[0]['type']})"
    name = devices.metal_device_name() if _ti_core.with_metal() else None
    return ("metal", name) if name else (None, "Metal runs on macOS only")


def backend(engine: str = "taichi") -> dict[str, Any]:
    """What runs ``engine`` ('taichi' or 'numpy') in this process: {engine, arch, precision, device}."""
    if engine != "taichi" or _current is None:
        return {"engine": engine, "arch": "cpu", "precision": "f64", "device": devices.cpu_name()}
    return {"engine": engine, **{k: _current[k] for k in ("arch", "precision", "device")}}


def ensure(arch: str = "cpu", precision: str = "f64") -> dict[str, Any]:
    """Initialise with these settings unless Taichi already runs with some settings."""
    if _current is None:
        return init(arch, precision)
    return dict(_current)

"""The two engines: Taichi against NumPy lane by lane (f64, and f32 in its own process), actuator slew
and limits, statuses that stop one boat while the others go on, one boat as an ensemble of one."""

import json
import math
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from taichi_sail.engines.api import CAPSIZED, NONFINITE, RUNNING, EnsembleSetup
from taichi_sail.engines.numpy_engine import NumpyEnsemble
from taichi_sail.model.params import BoatParams, WindParams
from taichi_sail.model.wind import draw_randoms

F32_BOUND = 1e-4
"""f32 Taichi against f64 NumPy after 60 s: |a - b| <= F32_BOUND * max(1, |b|) for every state element
(measured 2.7e-5: about 1e-3 m of position at a few hundred metres; a single-precision wind phase
omega t + phi carries ~1e-7 relative rounding that RK4 integrates)."""


def mixed_setup(n, seed=21, rng_seed=7):
    """n boats, each with its own design, wind parameters, wind randoms and commands."""
    rng = np.random.default_rng(rng_seed)
    boats = [BoatParams(**{f: float(rng.uniform(lo, hi)) for f, (lo, hi) in BoatParams.ranges().items()})
             for _ in range(n)]
    winds = [WindParams(float(rng.uniform(4, 12)), float(rng.uniform(0, 3)), float(rng.uniform(0, math.pi / 4)))
             for _ in range(n)]
    setup = EnsembleSetup.build(n, boats, winds, seed=seed)
    return setup, rng.uniform(-0.3, 0.3, n), rng.uniform(-1.2, 1.2, n)


def lane_error(a, b):
    return (np.abs(a - b) / np.maximum(np.abs(b), 1.0)).max()


@pytest.fixture(scope="module")
def taichi(ti_cpu):
    from taichi_sail.engines.taichi_engine import TaichiEnsemble

    return TaichiEnsemble


def test_taichi_matches_numpy_lane_by_lane_f64(taichi):
    setup, rudder, sail = mixed_setup(12)
    assert len({tuple(r) for r in setup.boats}) == 12 and len({tuple(r) for r in setup.wind}) == 12
    engines = [taichi(setup), NumpyEnsemble(setup)]
    for e in engines:
        e.command(rudder=rudder, sail=sail)
    for _ in range(3):  # 3 launches of 20 s = 60 s; the kernel resumes its wind recurrence each time
        for e in engines:
            e.advance(1000)
        a, b = (e.state() for e in engines)
        assert lane_error(a, b) <= 1e-9
        for q in ("rudder", "sail"):
            np.testing.assert_allclose(engines[0].get(q), engines[1].get(q), rtol=1e-12, atol=1e-12)
    assert engines[0].t == engines[1].t == pytest.approx(60.0)
    assert np.all(engines[1].get("status") == RUNNING)
    assert np.abs(b[:, :2]).max() > 50.0  # the boats did sail
    np.testing.assert_allclose(engines[0].wind_at(), engines[1].wind_at(), rtol=1e-14)


F32_SCRIPT = textwrap.dedent("""
    import json, math, sys
    import numpy as np
    sys.path.insert(0, {tests!r})
    from test_engines import mixed_setup, lane_error
    from taichi_sail.engines import runtime
    from taichi_sail.engines.numpy_engine import NumpyEnsemble
    from taichi_sail.engines.taichi_engine import TaichiEnsemble
    runtime.init({arch!r}, "f32")
    setup, rudder, sail = mixed_setup(12)
    ti_ens, np_ens = TaichiEnsemble(setup), NumpyEnsemble(setup)
    for e in (ti_ens, np_ens):
        e.command(rudder=rudder, sail=sail)
        e.advance(3000)
    a, b = ti_ens.state(), np_ens.state()
    out = dict(precision=ti_ens.precision, dtype=str(ti_ens.get("x").dtype), error=float(lane_error(a, b)),
               position_error=float(np.abs(a[:, :2] - b[:, :2]).max()),
               status=ti_ens.get("status").tolist())
    # a new runtime (cpu f64) invalidates the f32 ensemble: it refuses to be used
    runtime.init("cpu", "f64")
    try:
        ti_ens.get("x")
        out["stale"] = "usable"
    except RuntimeError as exc:
        out["stale"] = str(exc)
    print(json.dumps(out))
""")


@pytest.mark.f32
@pytest.mark.slow
def test_taichi_f32_within_its_documented_bound(tmp_path):
    """f32 needs a fresh Taichi runtime, so it runs in its own process."""
    from pathlib import Path

    from conftest import TEST_ARCH

    code = F32_SCRIPT.format(tests=str(Path(__file__).parent), arch=TEST_ARCH)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["precision"] == "f32" and out["dtype"] == "float32"
    assert out["status"] == [RUNNING] * 12
    assert out["error"] <= F32_BOUND, out
    assert out["position_error"] < 0.01, out
    assert out["error"] > 1e-9  # it really ran in single precision
    assert "reset" in out["stale"], out


@pytest.mark.parametrize("engine", ["numpy", "taichi"])
def test_actuators_slew_at_their_rates_and_stay_in_their_limits(engine, request):
    cls = request.getfixturevalue("taichi") if engine == "taichi" else NumpyEnsemble
    ens = cls(EnsembleSetup.build(3, dt=0.02))
    np.testing.assert_allclose(ens.get("rudder"), 0.0)
    np.testing.assert_allclose(ens.get("sail"), math.pi / 4)
    ens.command(rudder=[2.0, -0.1, 0.0], sail=[-5.0, math.pi / 4, 1.0])
    # commands are clamped to |gamma| <= pi/4, |delta| <= pi/2
    np.testing.assert_allclose(ens.get("rudder_cmd"), [math.pi / 4, -0.1, 0.0])
    np.testing.assert_allclose(ens.get("sail_cmd"), [-math.pi / 2, math.pi / 4, 1.0])
    ens.advance(10)  # 0.2 s: rudder moves 1 rad/s, sail 0.5 rad/s
    np.testing.assert_allclose(ens.get("rudder"), [0.2, -0.1, 0.0], atol=1e-12)
    np.testing.assert_allclose(ens.get("sail"), [math.pi / 4 - 0.1, math.pi / 4, math.pi / 4 + 0.1], atol=1e-12)
    ens.advance(240)  # 5 s: everything has arrived and holds
    np.testing.assert_allclose(ens.get("rudder"), [math.pi / 4, -0.1, 0.0], atol=1e-12)
    np.testing.assert_allclose(ens.get("sail"), [-math.pi / 2, math.pi / 4, 1.0], atol=1e-12)


@pytest.mark.filterwarnings("ignore:overflow:RuntimeWarning", "ignore:invalid value:RuntimeWarning")
@pytest.mark.parametrize("engine", ["numpy", "taichi"])
def test_capsize_and_nonfinite_stop_one_boat_while_the_others_go_on(engine, request):
    cls = request.getfixturevalue("taichi") if engine == "taichi" else NumpyEnsemble
    randoms = draw_randoms(5, 4)
    ens = cls(EnsembleSetup.build(4, randoms=randoms))
    ens.set("beta", [0.0, 1.5, 0.0, 0.0])
    ens.set("beta_dot", [0.0, 20.0, 0.0, 0.0])   # boat 1 rolls over in the first step
    ens.set("vx", [0.0, 0.0, 1e200, 0.0])        # boat 2's drag overflows to inf
    ens.advance(10)
    status = ens.get("status")
    assert status.tolist() == [RUNNING, CAPSIZED, NONFINITE, RUNNING]
    stop = ens.get("stop_time")
    assert stop[1] == pytest.approx(0.02) and stop[2] == pytest.approx(0.02)
    assert np.isnan(stop[0]) and np.isnan(stop[3])
    s = ens.state()
    assert abs(s[1, 6]) >= math.pi / 2 and np.all(np.isfinite(s[1]))
    assert s[2, 2] == 1e200  # the last finite state is kept, nothing non-finite is stored
    frozen = s[1:3].copy()
    ens.advance(100)
    np.testing.assert_array_equal(ens.state()[1:3], frozen)  # stopped boats stay where they stopped
    assert np.all(np.isfinite(ens.state()[[0, 3]]))
    # boats 0 and 3 ran exactly as they do without their unlucky neighbours
    alone = cls(EnsembleSetup.build(2, randoms=randoms[[0, 3]]))
    alone.advance(110)
    np.testing.assert_allclose(ens.state()[[0, 3]], alone.state(), rtol=1e-13, atol=1e-13)


def test_one_boat_is_an_ensemble_of_one(taichi):
    setup, rudder, sail = mixed_setup(5)
    many = taichi(setup)
    many.command(rudder=rudder, sail=sail)
    many.advance(500)
    one = taichi(EnsembleSetup.build(1, setup.designs[3], WindParams(*setup.wind[3]), seed=21,
                                     randoms=draw_randoms(21, 1, first_boat=3)))
    one.command(rudder=rudder[3], sail=sail[3])
    one.advance(500)
    np.testing.assert_allclose(one.state()[0], many.state()[3], rtol=1e-13, atol=1e-13)


def test_same_seed_same_numbers(taichi):
    runs = []
    for _ in range(2):
        ens = taichi(EnsembleSetup.build(3, seed=99))
        ens.command(rudder=0.1, sail=0.5)
        ens.advance(300)
        runs.append(ens.state())
    np.testing.assert_array_equal(runs[0], runs[1])
    other = taichi(EnsembleSetup.build(3, seed=100))
    other.command(rudder=0.1, sail=0.5)
    other.advance(300)
    assert not np.allclose(other.state(), runs[0])


def test_taichi_state_is_one_array_per_quantity_and_set_round_trips(taichi):
    ens = taichi(EnsembleSetup.build(4))
    assert ens.precision == "f64"
    for name in ("x", "alpha", "beta_dot", "rudder", "sail_cmd"):
        value = np.arange(4) * 0.1 + 0.05
        ens.set(name, value)
        got = ens.get(name)
        assert got.shape == (4,) and got.dtype == np.float64
        np.testing.assert_array_equal(got, value)
    assert ens.get("status").dtype == np.int32


def test_refusing_an_absent_arch_leaves_the_running_runtime_alone():
    """A refused arch must not reset the CPU runtime already in use (it did before commit 9e5a88b)."""
    code = textwrap.dedent("""
        from taichi_sail.engines import runtime
        from taichi_sail.errors import ArchUnavailableError
        from taichi_sail.engines.api import EnsembleSetup
        from taichi_sail.engines.taichi_engine import TaichiEnsemble
        runtime.init("cpu", "f64")
        if runtime.resolve("cuda")[0] is not None:
            print("cuda present")
            raise SystemExit(0)
        e = TaichiEnsemble(EnsembleSetup.build(2))
        try:
            runtime.init("cuda", "f64")
        except ArchUnavailableError:
            pass
        e.advance(3)
        TaichiEnsemble(EnsembleSetup.build(2)).advance(3)
        print("ok")
    """)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    if proc.stdout.strip() == "cuda present":
        pytest.skip("this machine has CUDA; the refusal cannot be exercised")
    assert proc.returncode == 0 and proc.stdout.strip() == "ok", proc.stderr[-2000:]


def test_a_sweep_set_up_needs_its_winds_per_design():
    from taichi_sail.analysis.ensemble import build_setup
    from taichi_sail.errors import ParameterError

    designs = [BoatParams(length=6.0), BoatParams(length=10.0)]
    with pytest.raises(ParameterError, match="realizations"):
        build_setup(4, designs, WindParams(), seed=0)
    assert build_setup(4, designs, WindParams(), seed=0, realizations=2).n_boats == 4


def test_the_cpu_backend_shares_a_small_launch_between_the_cores(ti_cpu):
    """Taichi's default gives each thread one block of at least 512 boats, so a polar's launches of a few hundred
    boats ran on one core (tools/cpu_blocks.py measures it); the runtime asks for blocks of CPU_BLOCK_BOATS."""
    import taichi as ti

    from taichi_sail.engines import runtime

    if ti_cpu["arch"] != "cpu":
        pytest.skip(f"the tests run on {ti_cpu['arch']}")
    config = ti.lang.impl.current_cfg()
    assert config.make_cpu_multithreading_loop is False
    assert config.default_cpu_block_dim == runtime.CPU_BLOCK_BOATS == 8

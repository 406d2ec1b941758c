"""Ensemble.restart: some boats start again (own clock, new wind, new design) while the others sail on."""

import numpy as np
import pytest

from taichi_sail.engines.api import ARRIVED, OBSERVED_QUANTITIES, RUNNING, EnsembleSetup
from taichi_sail.engines.numpy_engine import NumpyEnsemble
from taichi_sail.engines.taichi_engine import TaichiEnsemble
from taichi_sail.errors import ParameterError
from taichi_sail.model.params import BoatParams, WindParams
from taichi_sail.model.wind import draw_randoms

ENGINES = [TaichiEnsemble, NumpyEnsemble]
RUDDER = np.array([0.1, -0.2, 0.05, 0.3, -0.1])


@pytest.fixture(autouse=True)
def _taichi(ti_cpu):
    return ti_cpu


@pytest.mark.parametrize("engine", ENGINES)
def test_a_restarted_boat_sails_as_a_new_ensemble_of_one(engine):
    big = engine(EnsembleSetup.build(5, seed=3))
    big.command(rudder=RUDDER, sail=0.5)
    big.advance(37)
    others = big.snapshot()
    r = draw_randoms(9, 2)
    new = [(r[0], WindParams(mean=6.0), BoatParams(length=6.0)), (r[1], WindParams(mean=10.0, std=2.0), BoatParams())]
    big.restart([1, 3], randoms=r, wind=[n[1] for n in new], designs=[n[2] for n in new])
    after = big.snapshot()
    for k in others:  # the others are untouched
        np.testing.assert_array_equal(after[k][[0, 2, 4]], others[k][[0, 2, 4]], err_msg=k)
    np.testing.assert_array_equal(big.boat_time(), [0.74, 0.0, 0.74, 0.0, 0.74])
    big.command(rudder=RUDDER, sail=0.5)
    for _ in range(5):
        big.advance(10)
    for lane, (randoms, wind, design) in zip([1, 3], new):
        one = engine(EnsembleSetup.build(1, design, wind, randoms=randoms))
        one.advance(13)
        one.restart([0])  # nothing new: only the clock and the state go back to the start
        one.command(rudder=RUDDER[lane], sail=0.5)
        for _ in range(5):
            one.advance(10)
        a, b = big.snapshot(), one.snapshot()
        for k in a:
            if k != "start_step":
                np.testing.assert_array_equal(a[k][lane], b[k][0], err_msg=k)
    assert big.boat_time()[1] == pytest.approx(1.0) and big.t == pytest.approx(1.74)


def test_engines_agree_after_a_restart():
    runs = []
    for engine in ENGINES:
        e = engine(EnsembleSetup.build(3, seed=1))
        e.command(rudder=RUDDER[:3], sail=0.6)
        e.advance(50)
        e.restart([2, 0], randoms=draw_randoms(4, 2), wind=[WindParams(mean=9.0), WindParams(dir_std=0.5)])
        e.command(rudder=RUDDER[:3], sail=0.6)
        e.advance(200)
        runs.append(e.observed())
    for k in OBSERVED_QUANTITIES:
        np.testing.assert_allclose(runs[0][k], runs[1][k], rtol=1e-9, atol=1e-9, err_msg=k)


@pytest.mark.parametrize("engine", ENGINES)
def test_restart_resumes_a_stopped_boat_and_the_wind_follows_its_clock(engine):
    e = engine(EnsembleSetup.build(2, seed=5))
    e.set_autopilot(True, 30.0, -40.0, arrival_radius=60.0)  # within reach at once
    e.advance(20)
    assert np.all(e.get("status") == ARRIVED)
    e.restart(np.array([1]))
    assert e.get("status").tolist() == [ARRIVED, RUNNING] and e.get("mode")[1] == 0
    e.advance(7)
    w = e.wind_at()  # NumPy, at each boat's own time, against the kernel's last evaluation
    np.testing.assert_allclose(w[1], [e.get("wind_x")[1], e.get("wind_y")[1]], rtol=1e-12)
    np.testing.assert_allclose(e.boat_time(), [e.t, 7 * e.dt])


@pytest.mark.parametrize("engine", ENGINES)
def test_restart_refuses_bad_input_and_changes_nothing(engine):
    e = engine(EnsembleSetup.build(3, seed=5))
    e.advance(3)
    before = e.snapshot()
    for kwargs in ({"boats": [3]}, {"boats": [1, 1]}, {"boats": [0.5]},
                   {"boats": [0], "randoms": np.zeros((1, 2, 2, 16))},
                   {"boats": [0, 1], "wind": [WindParams()]}, {"boats": [0], "designs": ["big"]},
                   {"boats": [0], "randoms": draw_randoms(1, 1), "wind": [WindParams()] * 2}):
        with pytest.raises(ParameterError):
            e.restart(**kwargs)
    after = e.snapshot()
    for k in before:
        np.testing.assert_array_equal(before[k], after[k], err_msg=k)
    np.testing.assert_array_equal(e.setup.omega, EnsembleSetup.build(3, seed=5).omega)


@pytest.mark.parametrize("engine", ENGINES)
def test_stop_ends_boats_at_their_own_time(engine):
    e = engine(EnsembleSetup.build(3, seed=2))
    e.advance(10)
    e.restart([2])
    e.advance(5)
    e.stop(np.array([0, 2]))
    x = e.get("x")
    e.advance(5)
    assert e.get("status").tolist() == [ARRIVED, RUNNING, ARRIVED]
    np.testing.assert_allclose(e.get("stop_time")[[0, 2]], [0.3, 0.1])
    assert e.get("x")[0] == x[0] and e.get("x")[1] != x[1]
    with pytest.raises(ParameterError, match="status"):
        e.stop([1], RUNNING)

"""The autopilot polar's cheaper searches (``taichi_sail.analysis.polar``): the sail search finds the grid's best
on curves with one maximum, the steady beat's line search, the windward mode only where the helm reads it,
and the cache lookup that computes nothing. The runs are replaced by a synthetic steady state here, so each
search is checked against the full grid exactly; tests/test_autopilot.py runs the real kernels."""

import math

import numpy as np
import pytest

import taichi_sail.analysis.polar as P
from taichi_sail.control.settings import AutopilotSettings
from taichi_sail.model.params import BoatParams


def synthetic_runs(best_sail_of, calls):
    """A stand-in for ``_heading_hold``: per run a steady state whose speed has one maximum over the sail
    angle, at ``best_sail_of(speed, twa)`` rad; VMG and course follow from the speed and the heading."""

    def heading_hold(designs, make_engine, d_i, speed, twa, sail, gain, duration, measure, dt, work=None):
        calls.append(len(d_i))
        top = best_sail_of(speed, twa) + 0.01 * np.asarray(d_i)
        v = (0.3 + 0.05 * speed) * (1.0 + 0.2 * np.sin(np.abs(twa))) * np.exp(-((sail - top) / 0.4) ** 2) \
            + 0.02 * gain
        course = np.abs(twa)
        return {"speed": v, "upwind": v * np.cos(course), "course": course, "heel": np.full(len(d_i), 0.1),
                "ok": np.ones(len(d_i), dtype=bool)}

    return heading_hold


@pytest.mark.parametrize("step", [2, 3, 4])
def test_the_sail_search_finds_the_grid_best_of_a_curve_with_one_maximum_in_fewer_runs(monkeypatch, step):
    designs = [BoatParams(), BoatParams(length=6.0)]
    kwargs = dict(wind_speeds=(4.0, 8.0, 12.0), twa_deg=range(0, 181, 15), windward=None, duration=60.0,
                  measure=30.0)

    def best_sail_of(speed, twa):
        return 0.2 + 0.6 * np.abs(twa) / np.pi + 0.01 * speed

    full_calls, search_calls = [], []
    monkeypatch.setattr(P, "_heading_hold", synthetic_runs(best_sail_of, full_calls))
    full = P.compute_polar(designs, None, **kwargs)
    monkeypatch.setattr(P, "_heading_hold", synthetic_runs(best_sail_of, search_calls))
    searched = P.compute_polar(designs, None, sail_step=step, **kwargs)
    for name in ("sail_table", "vmg_up_sail", "vmg_down_sail", "vmg_up", "vmg_down"):
        np.testing.assert_array_equal(getattr(searched, name), getattr(full, name), err_msg=name)
    for key in ("angle", "sail", "vmg"):
        np.testing.assert_array_equal(searched.beat[key], full.beat[key])
    grid_runs = full_calls[0]
    assert sum(search_calls[:-1]) < 0.75 * grid_runs, (search_calls, grid_runs)  # the last launch is the beat's


def test_the_sail_search_tries_the_first_and_last_sail_and_never_a_run_twice(monkeypatch):
    seen = []

    def heading_hold(designs, make_engine, d_i, speed, twa, sail, gain, duration, measure, dt, work=None):
        seen.extend(zip(d_i.tolist(), speed.tolist(), twa.tolist(), np.round(sail, 12).tolist()))
        return synthetic_runs(lambda v, a: np.full_like(a, 1.5), [])(designs, make_engine, d_i, speed, twa, sail,
                                                                      gain, duration, measure, dt)

    monkeypatch.setattr(P, "_heading_hold", heading_hold)
    sails = np.radians(np.arange(0, 91, 5.0))
    out = P._sail_search([BoatParams()], None, np.zeros(2, int), np.array([6.0, 10.0]), np.array([1.0, 2.0]),
                         np.zeros(2), sails, 4, lambda r: (np.where(r["tried"], r["speed"], -np.inf),), 10.0, 5.0,
                         0.05, None)
    assert len(seen) == len(set(seen))
    assert out["tried"][:, 0].all() and out["tried"][:, -1].all()
    best = np.argmax(np.where(out["tried"], out["speed"], -np.inf), axis=1)
    assert (np.degrees(sails[best]) == 85.0).all()  # 1.5 rad is 85.9 deg: the grid's best is 85
    assert out["tried"][np.arange(2), best - 1].all() and out["tried"][np.arange(2), best + 1].all()


def test_the_line_search_of_the_steady_beat_runs_two_lines_of_its_grid(monkeypatch):
    calls = []
    monkeypatch.setattr(P, "_heading_hold", synthetic_runs(lambda v, a: 0.6 + 0.0 * a, calls))
    r = dict(P.BEAT_REFINEMENT, line_search=True)
    beat = P._steady_beat([BoatParams()], None, np.array([8.0]), np.array([[1.2]]), np.array([[0.6]]), 0.05, r)
    n_angles, n_sails = len(r["twa_offsets_deg"]), len(r["sail_offsets_deg"])
    assert calls == [n_angles, n_sails]
    assert np.isfinite(beat["refined_vmg"]).sum() == n_angles + n_sails - 1
    assert beat["sail"][0, 0] == pytest.approx(0.6)  # the synthetic speed peaks at sail 0.6 rad


@pytest.mark.parametrize("max_wind, rows", [(10.0, (4.0, 6.0, 8.0, 10.0)), (0.0, ()), (4.0, (4.0,)),
                                            (8.5, (4.0, 6.0, 8.0, 10.0)), (12.0, (4.0, 6.0, 8.0, 10.0, 12.0)),
                                            (10.01, (4.0, 6.0, 8.0, 10.0, 12.0))])
def test_the_windward_mode_is_searched_at_the_rows_the_helm_can_read(max_wind, rows):
    """The helm reads the windward angle at the slow mean wind's speed m < windward_max_wind, interpolating
    linearly between POLAR_WIND_SPEEDS (clamped): row i has weight only for m between rows i-1 and i+1."""
    speeds = np.array(P.POLAR_WIND_SPEEDS)
    read = set()
    for m in np.linspace(0.0, 14.0, 1401):
        if m >= max_wind:
            continue
        u = min(max((m - speeds[0]) / 2.0, 0.0), len(speeds) - 1.0)
        j = min(int(math.floor(u)), len(speeds) - 2)
        f = u - j
        read.add(speeds[j]) if f < 1.0 else None
        read.add(speeds[j + 1]) if f > 0.0 else None
    assert P.windward_speeds(AutopilotSettings(windward_max_wind=max_wind)) == rows
    assert read <= set(rows)


def test_angles_interpolate_the_windward_mode_over_the_speeds_where_it_was_searched(monkeypatch):
    calls = []
    monkeypatch.setattr(P, "_heading_hold", synthetic_runs(lambda v, a: 0.5 + 0.02 * v, calls))
    grid = dict(P.WINDWARD_GRID, gains=(0.45,), twa_deg=(30, 40), duration=10.0, measure=5.0)
    polar = P.compute_polar([BoatParams()], None, twa_deg=range(0, 181, 30), windward=grid, duration=10.0,
                            measure=5.0, windward_speeds=(4.0, 6.0, 8.0, 10.0))
    assert np.isnan(polar.windward["angle"][0, 4]) and np.isfinite(polar.windward["angle"][0, :4]).all()
    a = polar.autopilot_angles(0)
    assert a.windward_sail[4] == a.windward_sail[3]  # held beyond the last speed searched
    assert all(np.isfinite(a.windward_angle))


def test_the_cache_lookup_computes_nothing_and_the_key_follows_windward_max_wind_and_the_backend(monkeypatch,
                                                                                                 tmp_path):
    monkeypatch.setenv("TAICHI_SAIL_CACHE", str(tmp_path))
    monkeypatch.setattr(P, "_memory", {})
    odd = BoatParams(length=5.123457)
    assert P.cached_angles([odd]) == [None]
    monkeypatch.setattr(P, "autopilot_polar", lambda designs, make_engine, settings=None, dt=0.02, progress=None:
                        FakePolar(len(designs)))
    angles = P.autopilot_angles([odd], None)
    monkeypatch.setattr(P, "_memory", {})
    assert P.cached_angles([odd]) == angles  # from the disk cache
    assert P.cached_angles([odd], AutopilotSettings(windward_max_wind=8.0)) == [None]
    assert P.cached_angles([odd], backend=("cpu", "f64")) == angles
    assert P.cached_angles([odd], backend=("vulkan", "f32")) == [None]
    assert P._cache_key(odd, AutopilotSettings(), 0.02) == P._cache_key(odd, AutopilotSettings(), 0.05)


class FakePolar:
    def __init__(self, n):
        self.n = n

    def autopilot_angles(self, i):
        return P.PolarAngles(beat_angle=(1.0,) * 5, run_angle=(2.5,) * 5)


def test_the_windward_search_of_angle_and_sail_finds_the_grid_best_of_a_ridge(monkeypatch):
    """VMG with one maximum along each heading's sails and one along the headings (a ridge, as the windward
    mode's is): the angle and sail searches give the full grid's pick with fewer runs."""
    calls = []

    def heading_hold(designs, make_engine, d_i, speed, twa, sail, gain, duration, measure, dt, work=None):
        calls.append(len(d_i))
        ridge = 0.6 + 0.8 * (twa - 0.6)  # the best sail of each heading, rad
        vmg = 0.3 - (twa - 0.62 - 0.002 * speed) ** 2 * 4.0 - (sail - ridge) ** 2 * 8.0
        return {"speed": vmg + 1.0, "upwind": vmg, "course": np.abs(twa), "heel": np.zeros(len(d_i)),
                "ok": np.ones(len(d_i), dtype=bool)}

    monkeypatch.setattr(P, "_heading_hold", heading_hold)
    grid = dict(P.WINDWARD_GRID, gains=(0.45,))
    speeds, searched = np.array([4.0, 8.0, 12.0]), np.array([True, True, False])
    full = P._windward_mode([BoatParams()], None, speeds, searched, grid, 0.05)
    n_full = sum(calls)
    calls.clear()
    fast = P._windward_mode([BoatParams()], None, speeds, searched, dict(grid, sail_step=2, angle_step=2), 0.05)
    for key in ("angle", "sail", "vmg"):
        np.testing.assert_array_equal(fast[key], full[key])
    assert np.isnan(fast["angle"][0, 2])
    assert sum(calls) < 0.8 * n_full, (sum(calls), n_full)


def test_the_steady_beat_centre_is_looked_for_from_its_angle_off_the_wind_to_the_beam(monkeypatch):
    """A run closer to the wind than ``from_deg`` that comes out best by luck does not set the centre."""
    def heading_hold(designs, make_engine, d_i, speed, twa, sail, gain, duration, measure, dt, work=None):
        upwind = np.where(np.abs(twa) < np.radians(20.0), 0.5, 0.1 * np.cos(np.abs(twa) - np.radians(60.0)))
        return {"upwind": upwind, "speed": np.ones(len(d_i)), "course": np.abs(twa), "heel": np.zeros(len(d_i)),
                "ok": np.ones(len(d_i), dtype=bool)}

    centres = []

    def steady_beat(designs, make_engine, speeds, centre_twa, centre_sail, dt, r, work=None):
        centres.append(np.degrees(centre_twa))
        return {key: np.zeros((1, len(speeds))) for key in ("angle", "sail", "vmg", "course")}

    monkeypatch.setattr(P, "_heading_hold", heading_hold)
    monkeypatch.setattr(P, "_steady_beat", steady_beat)
    for centre in (None, {"from_deg": 30.0}):
        P.compute_polar([BoatParams()], None, wind_speeds=(8.0,), twa_deg=tuple(range(0, 181, 15)),
                        sail_deg=(20.0, 40.0), beat_centre=centre)
    (everywhere,), (from_30,) = centres
    assert everywhere[0] < 20.0 and from_30[0] == pytest.approx(60.0)

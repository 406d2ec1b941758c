"""The autopilot's settings, its per-boat quantities and the polar data it reads.

The algorithm is described in ``taichi_sail.control.numpy_autopilot`` (its NumPy form, the
oracle) and runs inside the Taichi kernel in the same steps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from taichi_sail.model.params import check_real

MODE_MANUAL, MODE_HEADING, MODE_TARGET = 0, 1, 2

POLAR_WIND_SPEEDS = (4.0, 6.0, 8.0, 10.0, 12.0)
"""True wind speeds, m/s, at which the autopilot's angles are tabulated (the seed's range)."""

TABLE_TWA_STEP_DEG = 5
N_TABLE_TWA = 180 // TABLE_TWA_STEP_DEG + 1
"""The sail table's true wind angles: 0, 5, ..., 180 deg."""


@dataclass(frozen=True)
class AutopilotSettings:
    """Tuning constants, SI units, shared by every boat of an ensemble.

    Attributes
    ----------
    k_p : rudder per heading error, rad/rad.
    k_d : rudder per yaw rate, rad/(rad/s).
    wind_time_constant : low-pass time constant of the true-wind estimate, s.
    tack_hysteresis : how far past the layline (rad) before tacking or gybing.
    min_tack_interval : least time between two tacks or gybes, s.
    heel_limit : heel, rad, above which the sail is eased.
    heel_ease : sail eased per radian of heel beyond heel_limit, rad/rad.
    arrival_radius : default arrival radius, m.
    max_leeway_correction : largest angle, rad, by which the bow is turned off the bearing to
        make the course over ground point at the target.
    wear_instead_of_tack : 1 to change tack by turning through downwind (wearing), 0 to turn
        through the wind; this boat stalls head to wind, so 1 is the default.
    beat_corridor : while beating, also tack once the target lies this far (m) across the wind
        on the other side: when the laylines are far off (a boat that hardly gains to windward)
        the legs stay bounded.
    final_approach : within this distance (m) of a target it can fetch the boat steers straight
        at it, also where it would otherwise run on a gybe angle (a boat at 8 m/s on its gybe
        angle passed 10.4 m from the target, then turned hard, crash-gybed and capsized).
    shoot_reach : how far to windward, m per (m/s)^2 of boat speed, the boat's momentum carries it
        when it luffs up from a beat (measured: 12.9 m from 2.9 m/s, i.e. 1.55). Within
        ``final_approach`` of a target it cannot fetch, on its side of the wind and at most
        ``shoot_reach v^2`` to windward of the arrival circle, the boat "shoots" it: luffs up to
        ``pinch_angle`` and does not tack.
    shoot_coast : how far, m per (m/s)^2, the boat coasts along its track while shooting (measured:
        34 m from 2.9 m/s, i.e. 4.0); it shoots only targets within ``shoot_coast v^2``.
    pinch_angle : the true wind angle, rad, of the bow while shooting.
    reach_margin : height banked on a tight reach, rad. Steering straight at a target less than
        ``reach_margin`` outside the layline (beyond ``final_approach``), the bow points higher than
        the bearing by the shortfall, ``lay + reach_margin - |r|``: a header on the approach then
        leaves the target to leeward, not to windward, where this boat can hardly get back.
    header_tack : while beating, also tack once the wind has headed this tack by this much, rad,
        in a true wind of at least ``header_full_wind``: the filtered wind direction has turned
        toward the bow, away from the slow mean of ``mean_wind_time_constant``. In shifting wind
        the lifted tack is what gains to windward (pi: never).
    header_full_wind : below this estimated true wind speed, m/s, the header needed grows as
        ``header_tack header_full_wind / tws``: the boat beats at about half the speed in half
        the wind (1.6 m/s at 4 m/s, 3 m/s at 8), so a shift gains half as fast, and a tack costs
        the same 16 m (measured: at 4 m/s a 19 deg threshold beats both 10 deg and none).
    header_max_wind : above this estimated true wind speed, m/s, no tacks on headers: in strong
        wind every change of tack risks a knockdown (at 12 / 1.5 / 0.2 header tacks raised the
        upwind boats' capsizes from 25-28 % to 75-80 %).
    mean_wind_time_constant : time constant of the slow mean wind the headers are measured from, s.
    wear_centre_wind : in an estimated true wind of at least this, m/s, the sail is sheeted to the
        centre line while wearing with the wind abaft the beam: it then crosses dead downwind with
        the boat instead of slamming across late (the sail slews at 0.5 rad/s) and knocking it
        down. In lighter wind it keeps its trim, which carries the boat round faster.
    foot_angle, foot_time, pinch_angle_light, pinch_angle_strong, pinch_time_light, pinch_time_strong,
    pinch_wind_light, pinch_wind_strong : the pinch-and-foot cycle of a beat in steady wind. The bow
        bears away to ``foot_angle`` (rad from the wind) for ``foot_time`` s, which builds speed, then
        luffs up to the pinch angle for the pinch time, where the keel turns that momentum to
        windward, and so on. Angle and time are the ``_light`` values at or below ``pinch_wind_light``
        and the ``_strong`` ones at or above ``pinch_wind_strong`` (m/s of estimated true wind),
        linear in between (a step at ``pinch_wind_light`` if ``pinch_wind_strong`` is not above it):
        in stronger wind a shorter, lower pinch (measured at 12 m/s: 45 deg and 15 s make +0.02 m/s,
        47 deg or 16 s lose 0.2 m/s). In steady 8 m/s the cycle makes about +0.16 m/s to windward,
        against the polar's steady best of +0.001 m/s (``docs/autopilot.md``). The cycle runs only at
        the wind speeds where the design's calibration found it gains (``PolarAngles.pinch_cycle``).
    pinch_max_gust : the cycle runs only while the boat's gust level (``wind_gust``: |wind estimate -
        mean wind| / |mean wind|, low-passed with ``mean_wind_time_constant``) is below this, times
        ``min(1, pinch_wind_light / tws)``: in gusts and shifts it loses to the plain beat, which
        plays the shifts (at 8 / 1 / 0.2 the level is 0.13-0.18), and in strong wind a gust of the
        same relative size heels the boat more (at 12 / 0.5 / 0.1 cycling with 0.12 unscaled capsized
        1-4 % of the upwind boats, scaled 0-1 %). In steady wind the level settles at 0.02-0.03
        (0: never cycle).
    pinch_heel_limit : the heel limit, rad, while the cycle runs (``heel_limit`` otherwise): in steady
        wind no gust comes to knock the boat down, and at 12 m/s the cycle needs 45-50 deg of heel.
    """

    k_p: float = 1.2
    k_d: float = 2.0
    wind_time_constant: float = 5.0
    tack_hysteresis: float = math.radians(3.0)
    min_tack_interval: float = 15.0
    heel_limit: float = math.radians(40.0)
    heel_ease: float = 2.0
    arrival_radius: float = 10.0
    max_leeway_correction: float = math.radians(15.0)
    wear_instead_of_tack: float = 1.0
    beat_corridor: float = 1000.0
    final_approach: float = 50.0
    shoot_reach: float = 1.2
    shoot_coast: float = 3.5
    pinch_angle: float = math.radians(45.0)
    reach_margin: float = math.radians(20.0)
    header_tack: float = math.radians(10.0)
    header_full_wind: float = 8.0
    header_max_wind: float = 10.0
    mean_wind_time_constant: float = 150.0
    wear_centre_wind: float = 10.0
    foot_angle: float = math.radians(84.0)
    foot_time: float = 20.0
    pinch_angle_light: float = math.radians(48.0)
    pinch_angle_strong: float = math.radians(45.0)
    pinch_time_light: float = 18.0
    pinch_time_strong: float = 15.0
    pinch_wind_light: float = 8.0
    pinch_wind_strong: float = 12.0
    pinch_max_gust: float = 0.12
    pinch_heel_limit: float = math.radians(50.0)

    def __post_init__(self):
        bounds = {"k_p": (0.0, 20.0), "k_d": (0.0, 50.0), "wind_time_constant": (0.01, 600.0),
                  "tack_hysteresis": (0.0, 0.5), "min_tack_interval": (0.0, 600.0),
                  "heel_limit": (0.0, math.pi / 2), "heel_ease": (0.0, 100.0),
                  "arrival_radius": (0.1, 1000.0), "max_leeway_correction": (0.0, 1.0),
                  "wear_instead_of_tack": (0.0, 1.0), "beat_corridor": (1.0, 1e5),
                  "final_approach": (0.0, 1e4), "shoot_reach": (0.0, 100.0), "shoot_coast": (0.0, 100.0),
                  "pinch_angle": (0.1, math.pi / 2), "reach_margin": (0.0, math.pi / 2),
                  "header_tack": (0.01, math.pi), "header_full_wind": (0.1, 100.0), "header_max_wind": (0.0, 100.0),
                  "mean_wind_time_constant": (1.0, 1e4), "wear_centre_wind": (0.0, 100.0),
                  "foot_angle": (0.1, math.pi), "foot_time": (0.0, 600.0),
                  "pinch_angle_light": (0.1, math.pi / 2), "pinch_angle_strong": (0.1, math.pi / 2),
                  "pinch_time_light": (0.0, 600.0), "pinch_time_strong": (0.0, 600.0),
                  "pinch_wind_light": (0.0, 100.0), "pinch_wind_strong": (0.0, 100.0),
                  "pinch_max_gust": (0.0, 10.0), "pinch_heel_limit": (0.0, math.pi / 2)}
        for f in fields(self):
            low, high = bounds[f.name]
            object.__setattr__(self, f.name, check_real(f.name, getattr(self, f.name), low, high))

    def as_array(self) -> np.ndarray:
        """Packed for the kernels, in field order."""
        return np.array([getattr(self, f.name) for f in fields(self)], dtype=np.float64)


SETTING_INDEX = {f.name: i for i, f in enumerate(fields(AutopilotSettings))}


@dataclass(frozen=True)
class PolarAngles:
    """What the autopilot takes from one design's polar, tabulated at ``POLAR_WIND_SPEEDS``.

    beat_angle : (5,) true wind angle, rad, of best upwind VMG
    run_angle : (5,) true wind angle, rad, of best downwind VMG (pi: run straight)
    sail : (5, 37) sail angle |delta|, rad, giving the most speed at true wind angles 0..180 deg
    beat_sail, run_sail : (5,) |delta|, rad, giving those best VMGs (used while beating or running)
    beat_course : (5,) angle, rad, between the wind and the course over ground made good at the
        best upwind VMG: the beat angle plus the leeway. Targets closer to the wind than this
        cannot be fetched; the laylines are drawn with it (default: beat_angle, no leeway).
    pinch_cycle : (5,) 1.0 where this design's pinch-and-foot cycle was measured to make more to
        windward in steady wind than its plain beat (``polar.calibrate_pinch_cycle``), else 0.0
        (default: 1.0, for tests of the control law itself).
    """

    beat_angle: tuple
    run_angle: tuple
    sail: tuple = ()
    beat_sail: tuple = ()
    run_sail: tuple = ()
    beat_course: tuple = ()
    pinch_cycle: tuple = ()

    def as_row(self) -> np.ndarray:
        sail = np.asarray(self.sail, dtype=np.float64)
        if sail.size == 0:
            sail = np.full((len(POLAR_WIND_SPEEDS), N_TABLE_TWA), math.radians(40.0))
        beat_sail = np.asarray(self.beat_sail, float) if len(self.beat_sail) else sail[:, 0] * 0 + math.radians(30)
        run_sail = np.asarray(self.run_sail, float) if len(self.run_sail) else sail[:, 0] * 0 + math.radians(80)
        beat = np.asarray(self.beat_angle, float)
        course = np.maximum(np.asarray(self.beat_course, float), beat) if len(self.beat_course) else beat
        cycle = np.asarray(self.pinch_cycle, float) if len(self.pinch_cycle) else np.ones(len(POLAR_WIND_SPEEDS))
        return np.concatenate([beat, np.asarray(self.run_angle, float), beat_sail, run_sail, sail.ravel(), course,
                               cycle])


SAIL_COLUMN = 4 * len(POLAR_WIND_SPEEDS)
COURSE_COLUMN = SAIL_COLUMN + len(POLAR_WIND_SPEEDS) * N_TABLE_TWA
CYCLE_COLUMN = COURSE_COLUMN + len(POLAR_WIND_SPEEDS)
TABLE_WIDTH = CYCLE_COLUMN + len(POLAR_WIND_SPEEDS)


DEFAULT_ANGLES = PolarAngles(beat_angle=(math.radians(55.0),) * 5, run_angle=(math.radians(150.0),) * 5)
"""Used only until a polar is computed (tests of the control law itself)."""


def interpolate_angle(table_row: np.ndarray, wind_speed) -> tuple:
    """Beat and run angles at ``wind_speed`` (m/s), linear in the tabulated speeds, clamped."""
    speeds = np.asarray(POLAR_WIND_SPEEDS)
    n = len(speeds)
    beat = np.interp(wind_speed, speeds, table_row[:n])
    run = np.interp(wind_speed, speeds, table_row[n:])
    return beat, run


def wrap(angle):
    """Angle wrapped into [-pi, pi)."""
    return (np.asarray(angle) + math.pi) % (2.0 * math.pi) - math.pi


ZONE_DIRECT, ZONE_BEAT, ZONE_RUN, ZONE_SHOOT = 0, 1, 2, 3

AUTOPILOT_FLOATS = ("target_x", "target_y", "arrival_radius", "heading_setpoint", "last_tack_time",
                    "wind_est_x", "wind_est_y", "wind_mean_x", "wind_mean_y", "path_length", "max_heel",
                    "foot_start_time", "wind_gust")
"""Per-boat autopilot quantities, (N,) floats: target m, radius m, heading setpoint rad, time of
the last tack or gybe s, filtered true-wind estimate and its slow mean m/s (world; (0, 0) until
the first measurement), path sailed m, max |heel| rad, the time the current foot of the
pinch-and-foot cycle began s (the time of the last step when no cycle runs), and the gust level
(dimensionless, GUST_START until the first measurement)."""

AUTOPILOT_INTS = ("mode", "tack_side", "tacks", "gybes", "zone", "wearing")
"""Per-boat autopilot integers: MODE_*, the side of the wind the course lies on (+1: heading
counter-clockwise of the direction the wind comes from, -1: clockwise), tacks and gybes made, ZONE_*,
and the turn direction (+1 counter-clockwise, -1 clockwise, 0 none) while changing tack through downwind."""

GUST_START = 0.2
"""The gust level, |wind estimate - mean wind| / |mean wind| low-passed with the mean's time constant,
a boat assumes before it has measured any: about that of a gusty wind (at 8 / 1 / 0.2 it settles at
0.13-0.18, in steady wind at 0.02-0.03), so that no pinch-and-foot cycle starts in gusts. Lower is
not safe (at 8 / 1 / 0.2 the 5th percentile at 150 s is 0.146 from 0.2); higher delays the cycle
in steady wind (from 0.3 it starts about 250 s in at 12 m/s, from 0.2 about 140 s, and every
second before it the heel-limited plain beat there loses 0.18 m/s)."""

PINCH_WIND_SPAN_MIN = 1e-6
"""m/s: the least span between pinch_wind_light and pinch_wind_strong the interpolation divides by."""

SHOOT_END_SPEED = 0.5
"""A shoot ends when the boat has slowed to this, m/s."""

WEAR_DONE = math.radians(20.0)
"""A change of tack through downwind ends within this of the new heading, rad."""

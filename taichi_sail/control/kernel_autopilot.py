"""The autopilot's kernel form: ``ti.func``s that the Taichi engine's ``advance`` kernel calls for every boat
at every step, between the wind evaluation and the actuator slew.

The algorithm, and the numbering of its steps used below, is the module docstring of
``taichi_sail.control.numpy_autopilot`` (the NumPy form, the oracle these functions are tested against lane
by lane). Importing this module imports Taichi but starts no runtime: ``ti.func``s are compiled into the
kernels that call them, in the precision of the runtime those kernels run in.

Per boat, the kernel keeps the autopilot's memory in a ``Memory`` struct (the ``MEMORY_*`` quantities of
``settings``) and its orders in an ``Orders`` struct (``ORDER_*``), and calls ``step``. The two struct types are
the only part that depends on the precision (a struct's float fields take the precision when the type is made):
``autopilot_types()`` makes them for the runtime in force.
"""

import math  # no "from __future__ import annotations": Taichi reads the ti.template() annotations as objects
from typing import Any, NamedTuple

import taichi as ti

from .settings import (
    BEAT_COLUMN,
    BEAT_SAIL_COLUMN,
    COURSE_COLUMN,
    LEEWAY_MIN_SPEED,
    MODE_HEADING,
    MODE_TARGET,
    N_TABLE_TWA,
    POLAR_WIND_SPEEDS,
    POLAR_WIND_STEP,
    RUN_COLUMN,
    RUN_SAIL_COLUMN,
    SAIL_COLUMN,
    SETTING_INDEX,
    TABLE_TWA_STEP_DEG,
    WEAR_CENTRE_SPEED,
    WEAR_DONE,
    WINDWARD_COLUMN,
    WINDWARD_GAIN_COLUMN,
    WINDWARD_SAIL_COLUMN,
    ZONE_BEAT,
    ZONE_DIRECT,
    ZONE_RUN,
)

LIMIT_RUDDER_MAX, LIMIT_SAIL_MAX = 0, 1
"""Indices of the rudder and sail travel, rad, in the engine's actuator-limit array (``ActuatorLimits.as_array``)."""

vec2 = ti.math.vec2  # Taichi gives this type the runtime's float precision at every ti.init
PI = math.pi
S = SETTING_INDEX
NW = len(POLAR_WIND_SPEEDS)
W0 = POLAR_WIND_SPEEDS[0]
NA = N_TABLE_TWA
TWA_STEP = math.radians(TABLE_TWA_STEP_DEG)
SPEED_COLUMNS = (BEAT_COLUMN, RUN_COLUMN, BEAT_SAIL_COLUMN, RUN_SAIL_COLUMN, COURSE_COLUMN, WINDWARD_COLUMN,
                 WINDWARD_SAIL_COLUMN, WINDWARD_GAIN_COLUMN)
"""The per-speed quantities of a design's polar row that ``load_speed_table`` reads, in its order."""
SPEED_OFFSET = {column: k * NW for k, column in enumerate(SPEED_COLUMNS)}
"""Where each quantity's first speed lies in ``load_speed_table``'s vector."""
SPEED_TABLE_SIZE = len(SPEED_COLUMNS) * NW
"""The length of ``load_speed_table``'s vector."""


class AutopilotTypes(NamedTuple):
    """The per-boat struct types of the autopilot's kernel form, in one runtime's precision."""

    Memory: Any  # ti.types.struct: taichi ships no types
    Orders: Any


def autopilot_types() -> AutopilotTypes:
    """``Memory`` and ``Orders`` for the Taichi runtime in force (call after ``ti.init``)."""
    return AutopilotTypes(
        Memory=ti.types.struct(side=ti.i32, tacks=ti.i32, gybes=ti.i32, zone=ti.i32, wearing=ti.i32,
                               windward=ti.i32, last_tack_time=float, wind_est=vec2, wind_mean=vec2),
        Orders=ti.types.struct(mode=ti.i32, target=vec2, arrival_radius=float, heading_setpoint=float,
                               heading_gain=float, design=ti.i32,
                               speeds=ti.types.vector(len(SPEED_COLUMNS) * NW, float)))


@ti.func
def rot(v, phi):
    """v R(phi) for a row vector v."""
    c, s = ti.cos(phi), ti.sin(phi)
    return vec2(v[0] * c - v[1] * s, v[0] * s + v[1] * c)


@ti.func
def wrap(a):
    """a wrapped into [-pi, pi)."""
    return a - 2.0 * PI * ti.floor((a + PI) / (2.0 * PI))


@ti.func
def sign_of(a):
    """+1.0 for a >= 0, else -1.0."""
    return 1.0 if a >= 0.0 else -1.0


@ti.func
def load_speed_table(d, polar: ti.template()):
    """Design d's per-speed polar quantities (``SPEED_COLUMNS``, each over POLAR_WIND_SPEEDS), read once per launch:
    a read whose column differs from lane to lane is a gather on a vector backend, and the autopilot makes a dozen
    of them every step."""
    return ti.Vector([polar[d, column + j] for column in ti.static(SPEED_COLUMNS) for j in ti.static(range(NW))])


@ti.func
def no_speed_table():
    """The ``load_speed_table`` of a kernel compiled without the autopilot: zeros, never read."""
    return ti.Vector.zero(float, SPEED_TABLE_SIZE)


@ti.func
def polar_angle(speeds, column0: ti.template(), tws):
    """Linear interpolation, over the evenly spaced POLAR_WIND_SPEEDS (clamped), of the per-speed quantity starting at
    ``column0`` of the polar table, from a design's ``load_speed_table``."""
    u = ti.min(ti.max((tws - W0) / POLAR_WIND_STEP, 0.0), NW - 1.0)
    j = ti.min(ti.cast(ti.floor(u), ti.i32), NW - 2)
    f = u - j
    first = SPEED_OFFSET[column0]
    lo, hi = speeds[first], speeds[first + 1]
    for q in ti.static(range(1, NW - 1)):  # entries j and j + 1, chosen without an indexed read
        if j == q:
            lo, hi = speeds[first + q], speeds[first + q + 1]
    return lo + f * (hi - lo)


@ti.func
def table_sail(d, polar: ti.template(), tws, twa_abs):
    """Bilinear read of design d's sail table at (wind speed m/s, |true wind angle| rad), |delta| rad."""
    u = ti.min(ti.max((tws - W0) / POLAR_WIND_STEP, 0.0), NW - 1.0)
    j = ti.min(ti.cast(ti.floor(u), ti.i32), NW - 2)
    f = u - j
    v = ti.min(ti.max(twa_abs / TWA_STEP, 0.0), NA - 1.0)
    k = ti.min(ti.cast(ti.floor(v), ti.i32), NA - 2)
    g = v - k
    c0 = SAIL_COLUMN + j * NA + k
    c1 = c0 + NA
    lo = polar[d, c0] + g * (polar[d, c0 + 1] - polar[d, c0])
    hi = polar[d, c1] + g * (polar[d, c1 + 1] - polar[d, c1])
    return lo + f * (hi - lo)


@ti.func
def apparent_wind(wind, s, masthead_height):
    """The instrument: apparent wind at the masthead, hull frame, m/s, from the true wind (world) and the
    state s = [x, y, vx, vy, alpha, alpha_dot, beta, beta_dot]."""
    aw = rot(wind - vec2(s[2], s[3]), -s[4])
    aw[1] -= masthead_height * s[7]
    return aw


@ti.func
def motion_corrected(aw, s, masthead_height):
    """Step 1: the masthead reading without the mast's own motion as the boat heels (the vane's height and
    the heel rate are known): the apparent wind at the hull, hull frame, m/s."""
    return vec2(aw[0], aw[1] + masthead_height * s[7])


@ti.func
def estimate_wind(mem, aw, s, dt, settings: ti.template()):
    """Step 1: the true wind from the wind triangle, filtered, and its slow mean."""
    tw = rot(aw, s[4]) + vec2(s[2], s[3])
    gain = ti.min(1.0, dt / settings[S["wind_time_constant"]])
    slow = ti.min(1.0, dt / settings[S["mean_wind_time_constant"]])
    if mem.wind_est[0] == 0.0 and mem.wind_est[1] == 0.0:  # no estimate yet (true wind is never 0)
        mem.wind_est = tw
        mem.wind_mean = tw
    else:
        mem.wind_est += gain * (tw - mem.wind_est)
        mem.wind_mean += slow * (tw - mem.wind_mean)
    return mem


@ti.func
def target_zone(zone, r_abs, lay, run, dist, settings: ti.template()):
    """Step 3: the zone for a target at |r| from the wind, ``dist`` m away, given the last zone (hysteresis)."""
    hyst = settings[S["tack_hysteresis"]]
    new_zone = ZONE_DIRECT
    if zone == ZONE_BEAT:
        new_zone = ZONE_BEAT if r_abs < lay + hyst else ZONE_DIRECT
    elif zone == ZONE_RUN:
        new_zone = ZONE_RUN if r_abs > run - hyst else ZONE_DIRECT
    else:
        if r_abs < lay:
            new_zone = ZONE_BEAT
        elif r_abs > run:
            new_zone = ZONE_RUN
    if new_zone == ZONE_RUN and dist < settings[S["final_approach"]]:
        new_zone = ZONE_DIRECT  # close to the target: straight at it
    return new_zone


@ti.func
def turn_due(zone, side, r, dist, lay, angle, wind_from, wind_mean, tws, settings: ti.template()):
    """Step 3: whether a beat should tack (the other tack's layline, the corridor, a header) or a run gybe
    (the mirrored layline)."""
    hyst = settings[S["tack_hysteresis"]]
    other = -side * r  # the target's angle from the wind on the other side
    due = False
    if zone == ZONE_BEAT:
        # headed: the wind has turned toward the bow, away from its slow mean
        header = side * wrap(wind_from - ti.atan2(-wind_mean[1], -wind_mean[0]))
        due = (other >= lay - hyst
               or dist * ti.sin(other) >= settings[S["beat_corridor"]]
               or header >= settings[S["header_tack"]] * ti.max(1.0, settings[S["header_full_wind"]] / tws))
    elif zone == ZONE_RUN:
        if other < 0.0:
            other += 2.0 * PI
        due = other <= angle + hyst
    return due


@ti.func
def direct_heading(bearing, s, speed, dist, r, lay, beat, wind_from, settings: ti.template()):
    """Step 3, straight at the target: the course over ground on the bearing (leeway made good), height
    banked on a tight reach, never above the beat angle. Returns (heading rad, 1 if pinned at the beat angle)."""
    course = s[4]
    if speed > LEEWAY_MIN_SPEED:
        course = ti.atan2(s[3], s[2])
    lim = settings[S["max_leeway_correction"]]
    heading = bearing + ti.min(ti.max(wrap(s[4] - course), -lim), lim)
    if dist >= settings[S["final_approach"]]:
        short_by = ti.max(lay + settings[S["reach_margin"]] - ti.abs(r), 0.0)
        heading -= sign_of(r) * short_by
    twa = wrap(heading - wind_from)
    pinned = 0
    if ti.abs(twa) < beat:
        heading = wind_from + sign_of(twa) * beat
        pinned = 1
    return heading, pinned


@ti.func
def windward_helm(heading, zone, pinned, wearing, dist, side, wind_mean, speeds,
                  settings: ti.template()):
    """Step 3, the windward helm on a beat (or a reach pinned at the beat angle) in a slow mean wind below
    windward_max_wind: the polar's windward-mode angle (at the mean wind's speed) from the mean wind's
    direction. Returns (heading rad, 1 if under the windward helm)."""
    windward = 0
    mean_speed = wind_mean.norm()
    if ((zone == ZONE_BEAT or pinned == 1) and wearing == 0 and dist >= settings[S["final_approach"]]
            and mean_speed < settings[S["windward_max_wind"]]):
        heading = (ti.atan2(-wind_mean[1], -wind_mean[0])
                   + side * polar_angle(speeds, WINDWARD_COLUMN, mean_speed))
        windward = 1
    return heading, windward


@ti.func
def sail_command(s, aw, zone, pinned, wearing, windward, tws, wind_from, d, speeds, polar: ti.template(),
                 settings: ti.template(), limits: ti.template()):
    """Step 5: the sail from the polar at the estimated wind, to leeward, eased for heel; rad."""
    twa_h = wrap(s[4] - wind_from)
    mag = table_sail(d, polar, tws, ti.abs(twa_h))
    if zone == ZONE_BEAT or pinned == 1:
        mag = polar_angle(speeds, BEAT_SAIL_COLUMN, tws)
    elif zone == ZONE_RUN:
        mag = polar_angle(speeds, RUN_SAIL_COLUMN, tws)
    if windward == 1:
        mag = polar_angle(speeds, WINDWARD_SAIL_COLUMN, tws)
    if (wearing != 0 and ti.abs(twa_h) > PI / 2.0 and tws >= settings[S["wear_centre_wind"]]
            and vec2(s[2], s[3]).norm() > WEAR_CENTRE_SPEED):
        mag = 0.0  # strong wind: the sail crosses dead downwind on the centre line
    mag = ti.min(mag, limits[LIMIT_SAIL_MAX])
    trim = -mag if twa_h >= 0.0 else mag
    return depowered(trim, aw, s, settings, limits)


@ti.func
def depowered(trim, aw, s, settings: ti.template(), limits: ti.template()):
    """Step 5, depowering: the trim moved toward the angle along the apparent wind at the hull ``aw`` (hull
    frame; there the sail has neither lift nor drag), by the share the predicted heel to leeward lies
    beyond ``heel_limit`` over ``depower_span``; rad."""
    lee = 1.0 if aw[1] >= 0.0 else -1.0  # the apparent wind pushes the sail, and heels the boat, this way
    heel = lee * (s[6] + settings[S["heel_lookahead"]] * s[7])
    share = ti.min(ti.max((heel - settings[S["heel_limit"]]) / settings[S["depower_span"]], 0.0), 1.0)
    return trim + share * (along_apparent_wind(trim, aw, limits) - trim)


@ti.func
def along_apparent_wind(near, aw, limits: ti.template()):
    """The sail angle along the apparent wind at the hull ``aw`` (no lift, no drag): of the two alignments
    (pi apart), the one nearer ``near``, within the sail's travel; rad."""
    e = ti.atan2(aw[1], aw[0]) - near + PI / 2.0
    along = near + e - PI * ti.floor(e / PI) - PI / 2.0
    return ti.min(ti.max(along, -limits[LIMIT_SAIL_MAX]), limits[LIMIT_SAIL_MAX])


@ti.func
def rudder_command(s, heading, wearing, windward, windward_gain, orders, settings: ti.template(),
                   limits: ti.template()):
    """Step 4: leeway feed-forward plus PD on the heading error, the long way round while wearing; the windward
    helm (``windward_gain`` rad/rad), and a heading hold with its own ``heading_gain``, steer by that gain on
    the heading error alone (the polar's windward mode). Returns (rudder command rad, the wearing direction,
    0 once the wear is done)."""
    vel = vec2(s[2], s[3])
    leeway = 0.0
    if vel.norm() > LEEWAY_MIN_SPEED:
        leeway = wrap(ti.atan2(vel[1], vel[0]) - s[4])
    err = wrap(heading - s[4])
    if wearing != 0:
        if ti.abs(err) < WEAR_DONE or orders.mode != MODE_TARGET:
            wearing = 0
        else:
            e = wearing * (heading - s[4])  # the long way round, in the chosen direction
            err = wearing * (e - 2.0 * PI * ti.floor(e / (2.0 * PI)))
    rudder = leeway - settings[S["k_p"]] * err + settings[S["k_d"]] * s[5]
    if orders.mode == MODE_HEADING and orders.heading_gain > 0.0:
        rudder = -orders.heading_gain * err
    if windward == 1:
        rudder = -windward_gain * err
    if orders.mode == MODE_TARGET:
        # a fast turn heels the boat (the keel's side force): it eases off while the heel runs toward a capsize
        heel = ti.abs(s[6] + settings[S["heel_lookahead"]] * s[7]) - settings[S["heel_limit"]]
        span = settings[S["depower_span"]]
        rudder *= 1.0 - ti.min(ti.max((heel - span) / span, 0.0), 1.0)
    return ti.min(ti.max(rudder, -limits[LIMIT_RUDDER_MAX]), limits[LIMIT_RUDDER_MAX]), wearing


@ti.func
def steer_to_target(mem, orders, s, aw, t, tws, wind_from, polar: ti.template(), settings: ti.template(),
                    limits: ti.template()):
    """Steps 2, 3 and 5 for a boat in MODE_TARGET. Returns (memory, heading rad, sail command rad)."""
    d = orders.design
    vel = vec2(s[2], s[3])
    to_target = orders.target - vec2(s[0], s[1])
    dist = to_target.norm()
    bearing = ti.atan2(to_target[1], to_target[0])
    r = wrap(bearing - wind_from)
    beat = polar_angle(orders.speeds, BEAT_COLUMN, tws)
    run = polar_angle(orders.speeds, RUN_COLUMN, tws)
    lay = ti.max(polar_angle(orders.speeds, COURSE_COLUMN, tws), beat)
    new_zone = target_zone(mem.zone, ti.abs(r), lay, run, dist, settings)
    entering = new_zone != mem.zone and new_zone != ZONE_DIRECT
    if entering:
        mem.side = 1 if wrap(s[4] - wind_from) >= 0.0 else -1
    angle = beat if new_zone == ZONE_BEAT else run
    due = turn_due(new_zone, mem.side, r, dist, lay, angle, wind_from, mem.wind_mean, tws, settings)
    if (new_zone != ZONE_DIRECT and not entering and t - mem.last_tack_time >= settings[S["min_tack_interval"]]
            and due):
        mem.side = -mem.side
        mem.last_tack_time = t
        if new_zone == ZONE_BEAT:
            mem.tacks += 1
            if settings[S["wear_instead_of_tack"]] > 0.5:
                # change tack the long way round, through downwind: this boat stalls head to wind
                mem.wearing = -1 if wrap(wind_from + mem.side * angle - s[4]) >= 0.0 else 1
        else:
            mem.gybes += 1
    pinned = 0
    heading = 0.0
    if new_zone == ZONE_DIRECT:
        mem.side = 1 if r >= 0.0 else -1
        heading, pinned = direct_heading(bearing, s, vel.norm(), dist, r, lay, beat, wind_from, settings)
    else:
        heading = wind_from + mem.side * angle
    heading, windward = windward_helm(heading, new_zone, pinned, mem.wearing, dist, mem.side, mem.wind_mean,
                                      orders.speeds, settings)
    mem.zone = new_zone
    if mem.wearing == 0 and settings[S["wear_instead_of_tack"]] > 0.5:
        # a big turn whose short way crosses head to wind goes round through downwind
        short = wrap(heading - s[4])
        twa_now = wrap(s[4] - wind_from)
        if twa_now * (twa_now + short) < 0.0 and ti.abs(short) > PI / 2.0:
            mem.wearing = -1 if short >= 0.0 else 1
    mem.windward = windward if mem.wearing == 0 else 0
    sail_cmd = sail_command(s, aw, new_zone, pinned, mem.wearing, mem.windward, tws, wind_from, d, orders.speeds,
                            polar, settings, limits)
    return mem, heading, sail_cmd


@ti.func
def step(mem, orders, s, wind, t, dt, rudder_cmd, sail_cmd, masthead_height, polar: ti.template(),
         settings: ti.template(), limits: ti.template()):
    """One control step of one boat not in MODE_MANUAL, from its instruments (the state and the masthead
    apparent wind). Returns (memory, rudder command rad, sail command rad); MODE_HEADING leaves
    the sail command as it is."""
    aw = motion_corrected(apparent_wind(wind, s, masthead_height), s, masthead_height)
    mem = estimate_wind(mem, aw, s, dt, settings)
    heading = orders.heading_setpoint
    mem.windward = 0
    windward_gain = 0.0
    if orders.mode == MODE_TARGET:
        wind_from = ti.atan2(-mem.wind_est[1], -mem.wind_est[0])
        tws = mem.wind_est.norm()
        command_in_force = sail_cmd
        mem, heading, sail_cmd = steer_to_target(mem, orders, s, aw, t, tws, wind_from, polar, settings, limits)
        if t < settings[S["start_depower_time"]]:
            # the start of a run: no force on the sail until the heel rate shows in the prediction
            sail_cmd = along_apparent_wind(command_in_force, aw, limits)
        windward_gain = polar_angle(orders.speeds, WINDWARD_GAIN_COLUMN, tws)
    rudder_cmd, wearing = rudder_command(s, heading, mem.wearing, mem.windward, windward_gain, orders, settings,
                                         limits)
    mem.wearing = wearing
    return mem, rudder_cmd, sail_cmd

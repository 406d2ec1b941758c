"""The Taichi engine: one kernel launch advances N boats by K RK4 steps.

Boats are the outermost (parallel) loop and the K substeps run inside it, each boat in
registers. Dynamics are ``ti.func``s written per boat from the spec (section 5) and
``docs/model.md``; ``physics.py`` is the independent NumPy twin they are tested against.

Arrays are Taichi ndarrays, one per quantity, so the kernel is compiled once per
precision and reused by every ensemble (the bridge and browser app make many of size 1).

The wind (section 3.2) is evaluated exactly but cheaply: at the start of a launch, and
every ``WIND_RESYNC`` steps, sin and cos of each of the 32 phases are computed directly;
in between they are advanced by rotation through omega*dt/2 (sines of t + dt/2 and t + dt
from those of t), which is exact up to rounding (tests/test_wind.py bounds the difference
to direct evaluation over 1e5 steps). The phases' frequencies and offsets come from the boat's
randoms, which the kernel draws itself from (seed, wind number) with the same counter-based
SplitMix64 as ``wind.draw_randoms`` (bit for bit: the same 64-bit integer arithmetic and the same
float64 operations, rounded to the working precision at the end), so an ensemble drawn from a seed
stores no randoms; explicit randoms are read from arrays instead.

The boat table has one row per design (``design[i]`` picks it), the wind parameters one per boat.
"""

import math

import numpy as np

from taichi_sail.control.kernel_autopilot import build_kernel_autopilot
from taichi_sail.control.settings import AUTOPILOT_FLOATS, AUTOPILOT_INTS, MODE_MANUAL, MODE_TARGET, AutopilotSettings
from taichi_sail.engines import runtime
from taichi_sail.engines.api import (
    ARRIVED,
    CAPSIZED,
    FLOAT_QUANTITIES,
    INT_QUANTITIES,
    NONFINITE,
    OBSERVED_QUANTITIES,
    RUNNING,
    START_VALUES,
    Ensemble,
    EnsembleSetup,
)
from taichi_sail.model.physics import BOAT_COLUMNS, STATE_NAMES
from taichi_sail.model.wind import (
    FREQUENCY_DIVISORS,
    GOLDEN_GAMMA,
    HASHES_PER_BOAT,
    N_TERMS,
    frequencies_and_phases,
    seed_key,
)

WIND_RESYNC = 64
"""Steps between direct evaluations of the wind sines (bounds rounding drift)."""

_COL = {name: i for i, name in enumerate(BOAT_COLUMNS)}
_kernels: dict = {}


def _build_kernels():
    """Compile-once kernel set for the current Taichi runtime (keyed by its generation)."""
    import taichi as ti

    from taichi_sail.model.constants import GRAVITY, RHO_AIR, RHO_WATER

    vec2 = ti.math.vec2
    vec16 = ti.types.vector(16, float)
    PI = math.pi
    F2_ZERO = 0.0366  # 1/0.0366^2 = 746.5 > 745.2, where exp underflows past the least subnormal
    SQRT8 = math.sqrt(8.0)
    nd1 = ti.types.ndarray(dtype=float, ndim=1)
    nd2 = ti.types.ndarray(dtype=float, ndim=2)
    nd3 = ti.types.ndarray(dtype=float, ndim=3)
    ndi = ti.types.ndarray(dtype=ti.i32, ndim=1)
    nd64 = ti.types.ndarray(dtype=ti.f64, ndim=1)
    # NumPy arrays passed straight to a kernel need the precision named (``float`` resolves only for ti.ndarray)
    fp = ti.f64 if runtime.current()["precision"] == "f64" else ti.f32
    np1 = ti.types.ndarray(dtype=fp, ndim=1)
    np2 = ti.types.ndarray(dtype=fp, ndim=2)
    np3 = ti.types.ndarray(dtype=fp, ndim=3)
    C = _COL
    u64 = ti.u64
    HASHES = HASHES_PER_BOAT
    K_TWO_PI, K_WORD_SCALE = N_TERMS, N_TERMS + 1  # in wind_consts after the 16 frequency divisors

    @ti.func
    def rot(v, phi):
        """v R(phi) for a row vector v."""
        c, s = ti.cos(phi), ti.sin(phi)
        return vec2(v[0] * c - v[1] * s, v[0] * s + v[1] * c)

    @ti.func
    def softplus(u):
        return ti.max(u, 0.0) + ti.log(1.0 + ti.exp(-ti.abs(u)))

    @ti.func
    def f1(phi):
        q = phi * (phi - PI) / (phi - 25.0 * PI / 24.0)
        return q * q * q * q * q / 25.0

    @ti.func
    def f2(x):
        r = 0.0
        # below F2_ZERO, exp(-1/x^2) underflows to exactly 0 in f64 (and in f32): skip it
        if x > F2_ZERO:
            r = 2.0e4 * ti.exp(-1.0 / (x * x) - 12.0 * x)
        return r

    @ti.func
    def quad_drag(u):
        return ti.abs(u) * u

    @ti.func
    def rotc(v, c, s):
        """v R(phi) given c = cos(phi), s = sin(phi)."""
        return vec2(v[0] * c - v[1] * s, v[0] * s + v[1] * c)

    @ti.func
    def derivative(i, boat: ti.template(), s, cg, sg, cd, sd, wind):
        """d/dt of s = [x, y, vx, vy, alpha, alpha_dot, beta, beta_dot] (ti.Vector 8) of a boat of
        design row i of ``boat``, with the
        rudder and sail given by their cosines and sines (cg, sg, cd, sd: held through a step).

        cos and sin of alpha and beta are taken once per evaluation; every rotation of
        section 5 is built from them (angle sums by the addition formulas)."""
        L = boat[i, C["length"]]
        v = vec2(s[2], s[3])
        alpha, alpha_dot, beta, beta_dot = s[4], s[5], s[6], s[7]
        ca, sa = ti.cos(alpha), ti.sin(alpha)
        cb, sb = ti.cos(beta), ti.sin(beta)
        # relative velocities
        v_wh = rotc(wind - v, ca, -sa)
        v_ws = rotc(vec2(v_wh[0], v_wh[1] - boat[i, C["sail_lever"]] * beta_dot), cd, -sd)
        v_rh = rotc(-v, ca, -sa)
        v_rk_y = v_rh[1] + beta_dot * boat[i, C["keel_lever"]]
        v_rr = rotc(vec2(v_rh[0], v_rh[1] + beta_dot * boat[i, C["rudder_lever"]] + alpha_dot * L / 2.0), cg, -sg)
        # sail lift and drag: both scale with |v_WS|^2 (v_WS/|v_WS|)_y cos(beta) = |v_WS| v_WS,y cos(beta)
        ws_norm = v_ws.norm()
        side = ws_norm * v_ws[1] * cb * boat[i, C["sail_area"]]
        lift = vec2(0.0, 0.0)
        if ws_norm > 0.0:
            mag = ti.abs(RHO_AIR / 2.0 * side * f1(ti.abs(ti.atan2(v_ws[1], v_ws[0]))))
            # direction [1 0] R(delta + alpha + pi/2 sgn(v_WS,y))
            sgn = ti.math.sign(v_ws[1])
            c_da = cd * ca - sd * sa
            s_da = sd * ca + cd * sa
            lift = mag * vec2(-sgn * s_da, sgn * c_da)
        sail_drag = vec2(0.0, 0.0)
        w_norm = wind.norm()
        if w_norm > 0.0:
            sail_drag = ti.abs(RHO_AIR * side) * (wind / w_norm)
        H = boat[i, C["height"]]
        upper = rotc(RHO_AIR / 2.0 * vec2(quad_drag(v_wh[0]) * boat[i, C["width"]] * H * 0.1,
                                          quad_drag(v_wh[1]) * L * H), ca, sa)
        D_H = boat[i, C["hull_depth"]]
        lower = rotc(RHO_WATER / 2.0 * vec2(
            quad_drag(v_rh[0]) * boat[i, C["width"]] * D_H * 0.1 * (1.0 + f2(ti.abs(v_rh[0]) / L)),
            quad_drag(v_rh[1]) * L * D_H * (1.0 + f2(ti.abs(v_rh[1]) / L))), ca, sa)
        keel = rotc(vec2(0.0, RHO_WATER * quad_drag(v_rk_y) * boat[i, C["keel_area"]]), ca, sa)
        rudder_f = rotc(vec2(0.0, RHO_WATER * quad_drag(v_rr[1]) * boat[i, C["rudder_area"]]),
                        cg * ca - sg * sa, sg * ca + cg * sa)
        acc = (lift + sail_drag + upper + lower + keel + rudder_f) / boat[i, C["mass"]]
        # yaw: rudder at the stern (D6), damping opposes rotation (D7)
        yaw_m = (-L / 2.0 * rotc(rudder_f, ca, -sa)[1]
                 - alpha_dot * ti.abs(alpha_dot) * boat[i, C["keel_area"]] * RHO_WATER / 4.0)
        heel = (boat[i, C["sail_lever"]] * (lift + sail_drag)
                - boat[i, C["keel_lever"]] * keel - boat[i, C["rudder_lever"]] * rudder_f)
        roll_m = (rotc(heel, ca, -sa)[1] - boat[i, C["ballast_mass"]] * GRAVITY
                  * (D_H + boat[i, C["keel_depth"]]) * sb)
        return ti.Vector([s[2], s[3], acc[0], acc[1], alpha_dot, yaw_m / boat[i, C["yaw_inertia"]],
                          beta_dot, roll_m / boat[i, C["roll_inertia"]]])

    @ti.func
    def wind_from_sums(i, wind_par: ti.template(), sum_speed, sum_dir):
        speed = softplus(wind_par[i, 0] + wind_par[i, 1] / SQRT8 * sum_speed)
        direction = softplus(PI + wind_par[i, 2] / SQRT8 * sum_dir)
        return speed * vec2(ti.cos(direction), ti.sin(direction))

    @ti.func
    def splitmix64(z):
        """SplitMix64's output function (``wind._splitmix64``) on a u64, wrapping mod 2^64."""
        z ^= ti.bit_shr(z, 30)
        z *= u64(0xBF58476D1CE4E5B9)
        z ^= ti.bit_shr(z, 27)
        z *= u64(0x94D049BB133111EB)
        z ^= ti.bit_shr(z, 31)
        return z

    @ti.func
    def boat_hash(w, j, key):
        """Hash j of wind number w's stream: SplitMix64 of ((w * 32 + j + 1) * gamma + key)."""
        z = (ti.cast(w, u64) * u64(HASHES) + u64(j + 1)) * u64(GOLDEN_GAMMA) + key
        return splitmix64(z)

    @ti.func
    def word_uniform(h, high, consts: ti.template()):
        """The 32-bit word ``high`` (0 low, 1 high) of hash h as (word + 1) / 2^32, float64."""
        word = h & u64(0xFFFFFFFF)
        if high == 1:
            word = ti.bit_shr(h, 32)
        return (ti.cast(word, ti.f64) + 1.0) * consts[K_WORD_SCALE]

    @ti.func
    def wind_number(i, offset, period):
        w = ti.cast(i, ti.i64) + offset
        if period > 0:
            w = w % period
        return w

    @ti.func
    def wind_terms(w, f, counter, key, omega: ti.template(), phase: ti.template(), consts: ti.template()):
        """omega_k and phi_k of function f (0 speed, 1 direction) of wind number w, each vec16:
        drawn from the seed's key (counter != 0) or read from the explicit arrays."""
        om = vec16(0.0)
        ph = vec16(0.0)
        if counter != 0:
            # word f*32 + k holds r1_k and word f*32 + 16 + k holds r2_k (wind.RANDOMS_SHAPE);
            # hash m gives words 2m (low half) and 2m + 1 (high half)
            for j in ti.static(range(N_TERMS // 2)):
                h1 = boat_hash(w, f * HASHES // 2 + j, key)
                h2 = boat_hash(w, f * HASHES // 2 + N_TERMS // 2 + j, key)
                for b in ti.static(range(2)):
                    r1 = word_uniform(h1, b, consts)
                    r2 = word_uniform(h2, b, consts)
                    om[2 * j + b] = ti.cast(r1 / consts[2 * j + b], float)
                    ph[2 * j + b] = ti.cast(consts[K_TWO_PI] * r2 / r1, float)
        else:
            for k in ti.static(range(16)):
                om[k] = omega[w, f, k]
                ph[k] = phase[w, f, k]
        return om, ph

    @ti.func
    def load_phases(t, om, ph):
        s = vec16(0.0)
        c = vec16(0.0)
        for k in ti.static(range(16)):
            a = om[k] * t + ph[k]
            s[k] = ti.sin(a)
            c[k] = ti.cos(a)
        return s, c

    @ti.func
    def half_step_rotors(dt, om):
        cs = vec16(0.0)
        sn = vec16(0.0)
        for k in ti.static(range(16)):
            cs[k] = ti.cos(om[k] * dt / 2.0)
            sn[k] = ti.sin(om[k] * dt / 2.0)
        return cs, sn

    @ti.func
    def rotate_phases(s, c, cs, sn):
        """sin/cos of (a + b) from those of a and of b, elementwise."""
        return s * cs + c * sn, c * cs - s * sn

    ap = build_kernel_autopilot()  # the autopilot's kernel form (taichi_sail/control/kernel_autopilot.py)

    @ti.kernel
    def advance(n_steps: ti.i32, step0: ti.i32, dt: float,
                x: nd1, y: nd1, vx: nd1, vy: nd1, alpha: nd1, alpha_dot: nd1, beta: nd1, beta_dot: nd1,
                rudder: nd1, sail: nd1, rudder_cmd: nd1, sail_cmd: nd1,
                status: ndi, stop_time: nd1, start_step: ndi, wind_x: nd1, wind_y: nd1,
                mode: ndi, tack_side: ndi, tacks: ndi, gybes: ndi, zone: ndi, wearing: ndi, windward: ndi,
                target_x: nd1, target_y: nd1, arrival_radius: nd1, heading_setpoint: nd1, heading_gain: nd1,
                last_tack_time: nd1,
                wind_est_x: nd1, wind_est_y: nd1, wind_mean_x: nd1, wind_mean_y: nd1,
                path_length: nd1, max_heel: nd1,
                boat: nd2, wind_par: nd2, omega: nd3, phase: nd3, limits: nd1,
                settings: nd1, polar: nd2, design: ndi,
                counter: ti.i32, key: ti.u64, wind_offset: ti.i64, wind_period: ti.i64, wind_consts: nd64):
        for i in range(x.shape[0]):
            if status[i] == RUNNING:
                s = ti.Vector([x[i], y[i], vx[i], vy[i], alpha[i], alpha_dot[i], beta[i], beta_dot[i]])
                gam, dlt = rudder[i], sail[i]
                gam_cmd, dlt_cmd = rudder_cmd[i], sail_cmd[i]
                orders = ap["Orders"](mode=mode[i], target=vec2(target_x[i], target_y[i]),
                                      arrival_radius=arrival_radius[i], heading_setpoint=heading_setpoint[i],
                                      heading_gain=heading_gain[i], design=design[i])
                mem = ap["Memory"](side=tack_side[i], tacks=tacks[i], gybes=gybes[i], zone=zone[i], wearing=wearing[i],
                                   windward=windward[i], last_tack_time=last_tack_time[i],
                                   wind_est=vec2(wind_est_x[i], wind_est_y[i]),
                                   wind_mean=vec2(wind_mean_x[i], wind_mean_y[i]))
                path, heel_max = path_length[i], max_heel[i]
                d = design[i]
                masthead = boat[d, C["masthead_height"]]
                w_i = wind_number(i, wind_offset, wind_period)
                om0, ph0 = wind_terms(w_i, 0, counter, key, omega, phase, wind_consts)
                om1, ph1 = wind_terms(w_i, 1, counter, key, omega, phase, wind_consts)
                cs0, sn0 = half_step_rotors(dt, om0)
                cs1, sn1 = half_step_rotors(dt, om1)
                clock0 = step0 - start_step[i]  # the boat's own step count (restarted boats start at 0)
                t0 = clock0 * dt
                s0, c0 = load_phases(t0, om0, ph0)
                s1, c1 = load_phases(t0, om1, ph1)
                n = 0
                while n < n_steps:
                    t = (clock0 + n) * dt
                    if n > 0 and n % WIND_RESYNC == 0:
                        # drawn again rather than kept: 64 more values per boat would not stay in registers
                        om0, ph0 = wind_terms(w_i, 0, counter, key, omega, phase, wind_consts)
                        om1, ph1 = wind_terms(w_i, 1, counter, key, omega, phase, wind_consts)
                        s0, c0 = load_phases(t, om0, ph0)
                        s1, c1 = load_phases(t, om1, ph1)
                    w0 = wind_from_sums(i, wind_par, s0.sum(), s1.sum())
                    if orders.mode != MODE_MANUAL:
                        mem, gam_cmd, dlt_cmd = ap["step"](mem, orders, s, w0, t, dt, gam_cmd, dlt_cmd, masthead,
                                                           polar, settings, limits)
                    # actuators slew toward their commands, then hold through the step
                    gam += ti.min(ti.max(gam_cmd - gam, -limits[2] * dt), limits[2] * dt)
                    gam = ti.min(ti.max(gam, -limits[0]), limits[0])
                    dlt += ti.min(ti.max(dlt_cmd - dlt, -limits[3] * dt), limits[3] * dt)
                    dlt = ti.min(ti.max(dlt, -limits[1]), limits[1])
                    # wind at t + dt/2, t + dt
                    hs0, hc0 = rotate_phases(s0, c0, cs0, sn0)
                    hs1, hc1 = rotate_phases(s1, c1, cs1, sn1)
                    wh = wind_from_sums(i, wind_par, hs0.sum(), hs1.sum())
                    s0, c0 = rotate_phases(hs0, hc0, cs0, sn0)
                    s1, c1 = rotate_phases(hs1, hc1, cs1, sn1)
                    w1 = wind_from_sums(i, wind_par, s0.sum(), s1.sum())
                    cg, sg, cd, sd = ti.cos(gam), ti.sin(gam), ti.cos(dlt), ti.sin(dlt)
                    k1 = derivative(d, boat, s, cg, sg, cd, sd, w0)
                    k2 = derivative(d, boat, s + dt / 2.0 * k1, cg, sg, cd, sd, wh)
                    k3 = derivative(d, boat, s + dt / 2.0 * k2, cg, sg, cd, sd, wh)
                    k4 = derivative(d, boat, s + dt * k3, cg, sg, cd, sd, w1)
                    new = s + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
                    finite = 1
                    for q in ti.static(range(8)):
                        if not (new[q] - new[q] == 0.0):  # NaN and inf give NaN (fast_math is off)
                            finite = 0
                    n += 1
                    if finite == 0:
                        status[i] = NONFINITE
                        stop_time[i] = t + dt
                        break
                    path += ti.sqrt((new[0] - s[0]) ** 2 + (new[1] - s[1]) ** 2)
                    s = new
                    heel_max = ti.max(heel_max, ti.abs(s[6]))
                    if ti.abs(s[6]) >= PI / 2.0:
                        status[i] = CAPSIZED
                        stop_time[i] = t + dt
                        break
                    to_target = orders.target - vec2(s[0], s[1])
                    if orders.mode == MODE_TARGET and to_target.norm() <= orders.arrival_radius:
                        status[i] = ARRIVED
                        stop_time[i] = t + dt
                        break
                x[i], y[i], vx[i], vy[i] = s[0], s[1], s[2], s[3]
                alpha[i], alpha_dot[i], beta[i], beta_dot[i] = s[4], s[5], s[6], s[7]
                rudder[i], sail[i] = gam, dlt
                rudder_cmd[i], sail_cmd[i] = gam_cmd, dlt_cmd
                tack_side[i], tacks[i], gybes[i] = mem.side, mem.tacks, mem.gybes
                zone[i], wearing[i], windward[i] = mem.zone, mem.wearing, mem.windward
                last_tack_time[i] = mem.last_tack_time
                wind_est_x[i], wind_est_y[i] = mem.wind_est[0], mem.wind_est[1]
                wind_mean_x[i], wind_mean_y[i] = mem.wind_mean[0], mem.wind_mean[1]
                path_length[i], max_heel[i] = path, heel_max
                w_now = wind_from_sums(i, wind_par, s0.sum(), s1.sum())
                wind_x[i], wind_y[i] = w_now[0], w_now[1]

    @ti.kernel
    def wind_now(index: ndi, clock: ndi, dt: float, wind_par: nd2, omega: nd3, phase: nd3,
                 counter: ti.i32, key: ti.u64, wind_offset: ti.i64, wind_period: ti.i64, wind_consts: nd64,
                 wind_x: nd1, wind_y: nd1):
        """The wind of boats ``index`` at their own time clock * dt, evaluated directly, as ``advance``
        does at the start of a launch."""
        for k in range(index.shape[0]):
            i = index[k]
            w_i = wind_number(i, wind_offset, wind_period)
            om0, ph0 = wind_terms(w_i, 0, counter, key, omega, phase, wind_consts)
            om1, ph1 = wind_terms(w_i, 1, counter, key, omega, phase, wind_consts)
            s0, _ = load_phases(clock[k] * dt, om0, ph0)
            s1, _ = load_phases(clock[k] * dt, om1, ph1)
            w = wind_from_sums(i, wind_par, s0.sum(), s1.sum())
            wind_x[i], wind_y[i] = w[0], w[1]

    @ti.kernel
    def gather_observed(x: nd1, y: nd1, vx: nd1, vy: nd1, alpha: nd1, alpha_dot: nd1, beta: nd1, beta_dot: nd1,
                        rudder: nd1, sail: nd1, wind_x: nd1, wind_y: nd1, status: ndi, out: np2):
        """api.OBSERVED_QUANTITIES into the columns of out (N, 13); status as a float."""
        for i in range(x.shape[0]):
            out[i, 0], out[i, 1], out[i, 2], out[i, 3] = x[i], y[i], vx[i], vy[i]
            out[i, 4], out[i, 5], out[i, 6], out[i, 7] = alpha[i], alpha_dot[i], beta[i], beta_dot[i]
            out[i, 8], out[i, 9], out[i, 10], out[i, 11] = rudder[i], sail[i], wind_x[i], wind_y[i]
            out[i, 12] = ti.cast(status[i], fp)

    @ti.kernel
    def scatter1(index: ndi, values: np1, out: np1):
        for k in range(index.shape[0]):
            out[index[k]] = values[k]

    @ti.kernel
    def scatter1i(index: ndi, values: ndi, out: ndi):
        for k in range(index.shape[0]):
            out[index[k]] = values[k]

    @ti.kernel
    def scatter2(index: ndi, values: np2, out: np2):
        for k, j in ti.ndrange(index.shape[0], values.shape[1]):
            out[index[k], j] = values[k, j]

    @ti.kernel
    def scatter3(index: ndi, values: np3, out: np3):
        for k, j, q in ti.ndrange(index.shape[0], values.shape[1], values.shape[2]):
            out[index[k], j, q] = values[k, j, q]

    @ti.kernel
    def wind_series(n_steps: ti.i32, dt: float, boat_index: ti.i32, wind_par: nd2, omega: nd3, phase: nd3,
                    counter: ti.i32, key: ti.u64, wind_offset: ti.i64, wind_period: ti.i64, wind_consts: nd64,
                    out: nd2):
        """The kernel's wind (recurrence) at t = 0, dt/2, dt, ... for one boat: out (2 n + 1, 2)."""
        for _ in range(1):
            i = boat_index
            w_i = wind_number(i, wind_offset, wind_period)
            om0, ph0 = wind_terms(w_i, 0, counter, key, omega, phase, wind_consts)
            om1, ph1 = wind_terms(w_i, 1, counter, key, omega, phase, wind_consts)
            cs0, sn0 = half_step_rotors(dt, om0)
            cs1, sn1 = half_step_rotors(dt, om1)
            s0, c0 = load_phases(0.0, om0, ph0)
            s1, c1 = load_phases(0.0, om1, ph1)
            for n in range(n_steps):
                if n > 0 and n % WIND_RESYNC == 0:
                    s0, c0 = load_phases(n * dt, om0, ph0)
                    s1, c1 = load_phases(n * dt, om1, ph1)
                w = wind_from_sums(i, wind_par, s0.sum(), s1.sum())
                out[2 * n, 0], out[2 * n, 1] = w[0], w[1]
                hs0, hc0 = rotate_phases(s0, c0, cs0, sn0)
                hs1, hc1 = rotate_phases(s1, c1, cs1, sn1)
                w = wind_from_sums(i, wind_par, hs0.sum(), hs1.sum())
                out[2 * n + 1, 0], out[2 * n + 1, 1] = w[0], w[1]
                s0, c0 = rotate_phases(hs0, hc0, cs0, sn0)
                s1, c1 = rotate_phases(hs1, hc1, cs1, sn1)
            w = wind_from_sums(i, wind_par, s0.sum(), s1.sum())
            out[2 * n_steps, 0], out[2 * n_steps, 1] = w[0], w[1]

    @ti.kernel
    def status_counts(status: ndi) -> ti.types.vector(2, ti.i32):
        """(running, arrived) counted on the device: the run loop's only per-second read-back."""
        running = 0
        arrived = 0
        for i in range(status.shape[0]):
            if status[i] == 0:
                running += 1
            elif status[i] == 1:
                arrived += 1
        return ti.Vector([running, arrived])

    @ti.kernel
    def gather_first(k: ti.i32, src: nd1, out: nd1):
        for j in range(k):
            out[j] = src[j]

    return {"advance": advance, "wind_series": wind_series, "status_counts": status_counts,
            "gather_first": gather_first, "derivative": derivative, "wind_now": wind_now,
            "gather_observed": gather_observed,
            "scatter1": scatter1, "scatter1i": scatter1i, "scatter2": scatter2, "scatter3": scatter3,
            "rot": rot, "vec2": vec2}


def kernels() -> dict:
    """The kernel set of the current runtime, built on first use."""
    if runtime.current() is None:
        raise RuntimeError("Taichi is not initialised: call taichi_sail.engines.runtime.init(arch, precision) first")
    key = runtime.generation
    if key not in _kernels:
        _kernels.clear()
        _kernels[key] = _build_kernels()
    return _kernels[key]


class TaichiEnsemble(Ensemble):
    """N boats on the Taichi runtime initialised by ``runtime.init`` (arch and precision).

    Device memory per boat: the state and autopilot quantities (``FLOAT_QUANTITIES``,
    ``INT_QUANTITIES``), the wind parameters and the design index; per design one boat-table row;
    randoms only when they are explicit (``EnsembleSetup.randoms``).
    """

    engine_name = "taichi"

    def __init__(self, setup: EnsembleSetup, settings: AutopilotSettings | None = None):
        import taichi as ti

        super().__init__(setup, settings)
        settings = runtime.current()
        if settings is None:
            settings = runtime.init()
        self.generation = runtime.generation
        self.precision = settings["precision"]
        self.arch = settings["arch"]
        self.real = np.float64 if self.precision == "f64" else np.float32
        fp = ti.f64 if self.precision == "f64" else ti.f32
        n = self.n_boats
        self._arrays = {}
        for name in FLOAT_QUANTITIES + INT_QUANTITIES:
            # every boat starts alike: filled on the device, no (N,) host array
            self._arrays[name] = ti.ndarray(ti.i32 if name in INT_QUANTITIES else fp, shape=n)
            self._arrays[name].fill(START_VALUES[name])
        if setup.randoms is None:
            self._wind_source = (1, seed_key(setup.seed), setup.wind_offset, setup.wind_period)
            omega = phase = np.zeros((1, 2, N_TERMS))  # unread: the kernel draws the randoms
        else:
            self._wind_source = (0, 0, setup.wind_offset, setup.wind_period)
            omega, phase = frequencies_and_phases(setup.randoms)
        self._params = {}
        for name, value in (("boat", setup.design_table), ("wind_par", setup.wind), ("omega", omega),
                            ("phase", phase), ("limits", setup.limits.as_array())):
            self._params[name] = self._upload(value)
        consts = ti.ndarray(ti.f64, shape=N_TERMS + 2)
        consts.from_numpy(np.concatenate([FREQUENCY_DIVISORS, [2.0 * np.pi, 1.0 / 4294967296.0]]))
        self._params["wind_consts"] = consts
        self._design_index = ti.ndarray(ti.i32, shape=n)
        self._gathered: dict = {}
        self._upload_design_index()
        self._upload_autopilot_tables()
        self._write_wind_now(np.arange(n, dtype=np.int32))

    def bytes_per_boat(self) -> float:
        """Engine memory that grows with N, bytes per boat: the per-boat arrays (the design table,
        settings and polar table are per design)."""
        itemsize = np.dtype(self.real).itemsize
        per_boat = len(FLOAT_QUANTITIES) * itemsize + len(INT_QUANTITIES) * 4 + 4  # + the design index
        per_boat += 3 * itemsize  # wind parameters
        if self._wind_source[0] == 0 and self.setup.randoms.shape[0] == self.n_boats:
            per_boat += 2 * 2 * N_TERMS * itemsize  # explicit omega and phase
        return float(per_boat)

    def _upload(self, value: np.ndarray):
        import taichi as ti

        fp = ti.f64 if self.precision == "f64" else ti.f32
        arr = ti.ndarray(fp, shape=value.shape)
        arr.from_numpy(np.ascontiguousarray(value, dtype=self.real))
        return arr

    def _upload_autopilot_tables(self) -> None:
        self._params["settings"] = self._upload(self.settings_array)
        self._params["polar"] = self._upload(self.polar_table)

    def _upload_design_index(self) -> None:
        self._design_index.from_numpy(self.setup.design_index.astype(np.int32))
        if self._params["boat"].shape[0] != self.setup.design_table.shape[0]:  # now one row per boat
            self._params["boat"] = self._upload(self.setup.design_table)

    def _upload_randoms(self) -> None:
        s = self.setup
        omega, phase = frequencies_and_phases(s.randoms)
        self._params["omega"], self._params["phase"] = self._upload(omega), self._upload(phase)
        self._wind_source = (0, 0, s.wind_offset, s.wind_period)

    def _write_rows(self, name: str, index: np.ndarray, values: np.ndarray) -> None:
        self._check_alive()
        if name in INT_QUANTITIES:
            kernels()["scatter1i"](index, np.ascontiguousarray(values, dtype=np.int32), self._arrays[name])
        else:
            kernels()["scatter1"](index, np.ascontiguousarray(values, dtype=self.real), self._arrays[name])

    def _write_setup_rows(self, name: str, index: np.ndarray, values: np.ndarray) -> None:
        self._check_alive()
        values = np.ascontiguousarray(values, dtype=self.real)
        kernels()["scatter3" if values.ndim == 3 else "scatter2"](index, values, self._params[name])

    def _write_wind_now(self, index: np.ndarray) -> None:
        """The wind at the boats' own time, evaluated in the kernel's precision and arithmetic."""
        self._check_alive()
        index = np.ascontiguousarray(index, dtype=np.int32)
        clock = (self.steps_done - self.get("start_step")[index]).astype(np.int32)
        p, a = self._params, self._arrays
        kernels()["wind_now"](index, clock, self.dt, p["wind_par"], p["omega"], p["phase"], *self._wind_source,
                              p["wind_consts"], a["wind_x"], a["wind_y"])

    def _check_alive(self):
        if self.generation != runtime.generation:
            raise RuntimeError("this ensemble belongs to a Taichi runtime that was reset; build a new one")

    def get(self, name: str) -> np.ndarray:
        self._check_alive()
        return self._arrays[name].to_numpy()

    def set(self, name: str, values) -> None:
        self._check_alive()
        dtype = np.int32 if name in INT_QUANTITIES else self.real
        values = np.broadcast_to(np.asarray(values, dtype=dtype), (self.n_boats,))
        self._arrays[name].from_numpy(np.ascontiguousarray(values))

    def status_counts(self) -> tuple[int, int]:
        self._check_alive()
        running, arrived = kernels()["status_counts"](self._arrays["status"])
        return int(running), int(arrived)

    def get_first(self, names, k: int) -> dict[str, np.ndarray]:
        """The first k boats' values, copied on the device into small arrays first (no (N,) transfer)."""
        import taichi as ti

        self._check_alive()
        k = min(int(k), self.n_boats)
        out = {}
        for name in names:
            if name in INT_QUANTITIES:
                out[name] = self.get(name)[:k]
                continue
            key = (name, k)
            if key not in self._gathered:
                self._gathered[key] = ti.ndarray(ti.f64 if self.precision == "f64" else ti.f32, shape=max(k, 1))
            kernels()["gather_first"](k, self._arrays[name], self._gathered[key])
            out[name] = self._gathered[key].to_numpy()[:k]
        return out

    def observed(self) -> dict[str, np.ndarray]:
        self._check_alive()
        out = np.empty((self.n_boats, len(OBSERVED_QUANTITIES)), dtype=self.real)
        kernels()["gather_observed"](*(self._arrays[n] for n in OBSERVED_QUANTITIES), out)
        q = {n: out[:, k].astype(np.float64) for k, n in enumerate(OBSERVED_QUANTITIES)}
        q["status"] = q["status"].astype(np.int32)
        return q

    def _advance(self, n_steps: int) -> None:
        self._check_alive()
        a, p = self._arrays, self._params
        kernels()["advance"](n_steps, self.steps_done, self.dt,
                             *(a[n] for n in STATE_NAMES), a["rudder"], a["sail"], a["rudder_cmd"], a["sail_cmd"],
                             a["status"], a["stop_time"], a["start_step"], a["wind_x"], a["wind_y"],
                             *(a[n] for n in AUTOPILOT_INTS + AUTOPILOT_FLOATS),  # the kernel's argument order
                             p["boat"], p["wind_par"], p["omega"], p["phase"], p["limits"],
                             p["settings"], p["polar"], self._design_index,
                             *self._wind_source, p["wind_consts"])

    def sync(self) -> None:
        import taichi as ti

        ti.sync()

    def kernel_wind_series(self, n_steps: int, boat_index: int = 0) -> np.ndarray:
        """The wind as the kernel computes it at t = 0, dt/2, ..., n dt for one boat, (2n+1, 2)."""
        import taichi as ti

        fp = ti.f64 if self.precision == "f64" else ti.f32
        out = ti.ndarray(fp, shape=(2 * n_steps + 1, 2))
        p = self._params
        kernels()["wind_series"](n_steps, self.dt, boat_index, p["wind_par"], p["omega"], p["phase"],
                                 *self._wind_source, p["wind_consts"], out)
        return out.to_numpy()

"""The Taichi engine: one kernel launch advances N boats by K RK4 steps.

Boats are the outermost (parallel) loop and the K substeps run inside it, each boat in
registers. Dynamics are ``ti.func``s written per boat from the seed (section 5) and
``docs/model.md``; ``physics.py`` is the independent NumPy twin they are tested against.

Arrays are Taichi ndarrays, one per quantity, so the kernel is compiled once per
precision and reused by every ensemble (the bridge and browser app make many of size 1).

The wind (section 3.2) is evaluated exactly but cheaply: at the start of a launch, and
every ``WIND_RESYNC`` steps, sin and cos of each of the 32 phases are computed directly;
in between they are advanced by rotation through omega*dt/2 (sines of t + dt/2 and t + dt
from those of t), which is exact up to rounding (tests/test_wind.py bounds the difference
to direct evaluation over 1e5 steps).
"""



import math

import numpy as np

from . import runtime
from .engine import Ensemble, EnsembleSetup, start_state
from .physics import BOAT_COLUMNS, STATE_NAMES

WIND_RESYNC = 64
"""Steps between direct evaluations of the wind sines (bounds rounding drift)."""

_COL = {name: i for i, name in enumerate(BOAT_COLUMNS)}
_kernels: dict = {}


def _build_kernels():
    """Compile-once kernel set for the current Taichi runtime (keyed by its generation)."""
    import taichi as ti

    from .constants import GRAVITY, RHO_AIR, RHO_WATER

    vec2 = ti.math.vec2
    vec16 = ti.types.vector(16, float)
    PI = math.pi
    SQRT8 = math.sqrt(8.0)
    nd1 = ti.types.ndarray(dtype=float, ndim=1)
    nd2 = ti.types.ndarray(dtype=float, ndim=2)
    nd3 = ti.types.ndarray(dtype=float, ndim=3)
    ndi = ti.types.ndarray(dtype=ti.i32, ndim=1)
    C = _COL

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
        if x > 0.0:
            r = 2.0e4 * ti.exp(-1.0 / (x * x) - 12.0 * x)
        return r

    @ti.func
    def quad_drag(u):
        return ti.abs(u) * u

    @ti.func
    def derivative(i, boat: ti.template(), s, rudder, sail, wind):
        """d/dt of s = [x, y, vx, vy, alpha, alpha_dot, beta, beta_dot] (ti.Vector 8)."""
        L = boat[i, C["length"]]
        v = vec2(s[2], s[3])
        alpha, alpha_dot, beta, beta_dot = s[4], s[5], s[6], s[7]
        # relative velocities
        v_wh = rot(wind - v, -alpha)
        v_ws = rot(vec2(v_wh[0], v_wh[1] - boat[i, C["sail_lever"]] * beta_dot), -sail)
        v_rh = rot(-v, -alpha)
        v_rk_y = v_rh[1] + beta_dot * boat[i, C["keel_lever"]]
        v_rr = rot(vec2(v_rh[0], v_rh[1] + beta_dot * boat[i, C["rudder_lever"]] + alpha_dot * L / 2.0), -rudder)
        # sail lift and drag: both scale with |v_WS|^2 (v_WS/|v_WS|)_y cos(beta) = |v_WS| v_WS,y cos(beta)
        ws_norm = v_ws.norm()
        side = ws_norm * v_ws[1] * ti.cos(beta) * boat[i, C["sail_area"]]
        lift = vec2(0.0, 0.0)
        if ws_norm > 0.0:
            mag = ti.abs(RHO_AIR / 2.0 * side * f1(ti.abs(ti.atan2(v_ws[1], v_ws[0]))))
            th = sail + alpha + PI / 2.0 * ti.math.sign(v_ws[1])
            lift = mag * vec2(ti.cos(th), ti.sin(th))
        sail_drag = vec2(0.0, 0.0)
        w_norm = wind.norm()
        if w_norm > 0.0:
            sail_drag = ti.abs(RHO_AIR * side) / w_norm * wind
        H = boat[i, C["height"]]
        upper = rot(RHO_AIR / 2.0 * vec2(quad_drag(v_wh[0]) * boat[i, C["width"]] * H * 0.1,
                                         quad_drag(v_wh[1]) * L * H), alpha)
        D_H = boat[i, C["hull_depth"]]
        lower = rot(RHO_WATER / 2.0 * vec2(
            quad_drag(v_rh[0]) * boat[i, C["width"]] * D_H * 0.1 * (1.0 + f2(ti.abs(v_rh[0]) / L)),
            quad_drag(v_rh[1]) * L * D_H * (1.0 + f2(ti.abs(v_rh[1]) / L))), alpha)
        keel = rot(vec2(0.0, RHO_WATER * quad_drag(v_rk_y) * boat[i, C["keel_area"]]), alpha)
        rudder_f = rot(vec2(0.0, RHO_WATER * quad_drag(v_rr[1]) * boat[i, C["rudder_area"]]), rudder + alpha)
        acc = (lift + sail_drag + upper + lower + keel + rudder_f) / boat[i, C["mass"]]
        # yaw: rudder at the stern (D6), damping opposes rotation (D7)
        yaw_m = (-L / 2.0 * rot(rudder_f, -alpha)[1]
                 - alpha_dot * ti.abs(alpha_dot) * boat[i, C["keel_area"]] * RHO_WATER / 4.0)
        heel = (boat[i, C["sail_lever"]] * (lift + sail_drag)
                - boat[i, C["keel_lever"]] * keel - boat[i, C["rudder_lever"]] * rudder_f)
        roll_m = (rot(heel, -alpha)[1] - boat[i, C["ballast_mass"]] * GRAVITY
                  * (D_H + boat[i, C["keel_depth"]]) * ti.sin(beta))
        return ti.Vector([s[2], s[3], acc[0], acc[1], alpha_dot, yaw_m / boat[i, C["yaw_inertia"]],
                          beta_dot, roll_m / boat[i, C["roll_inertia"]]])

    @ti.func
    def wind_from_sums(i, wind_par: ti.template(), sum_speed, sum_dir):
        speed = softplus(wind_par[i, 0] + wind_par[i, 1] / SQRT8 * sum_speed)
        direction = softplus(PI + wind_par[i, 2] / SQRT8 * sum_dir)
        return speed * vec2(ti.cos(direction), ti.sin(direction))

    @ti.func
    def load_phases(i, f, t, omega: ti.template(), phase: ti.template()):
        s = vec16(0.0)
        c = vec16(0.0)
        for k in ti.static(range(16)):
            a = omega[i, f, k] * t + phase[i, f, k]
            s[k] = ti.sin(a)
            c[k] = ti.cos(a)
        return s, c

    @ti.func
    def half_step_rotors(i, f, dt, omega: ti.template()):
        cs = vec16(0.0)
        sn = vec16(0.0)
        for k in ti.static(range(16)):
            cs[k] = ti.cos(omega[i, f, k] * dt / 2.0)
            sn[k] = ti.sin(omega[i, f, k] * dt / 2.0)
        return cs, sn

    @ti.func
    def rotate_phases(s, c, cs, sn):
        """sin/cos of (a + b) from those of a and of b, elementwise."""
        return s * cs + c * sn, c * cs - s * sn

    @ti.kernel
    def advance(n_steps: ti.i32, step0: ti.i32, dt: float,
                x: nd1, y: nd1, vx: nd1, vy: nd1, alpha: nd1, alpha_dot: nd1, beta: nd1, beta_dot: nd1,
                rudder: nd1, sail: nd1, rudder_cmd: nd1, sail_cmd: nd1,
                status: ndi, stop_time: nd1,
                boat: nd2, wind_par: nd2, omega: nd3, phase: nd3, limits: nd1):
        for i in range(x.shape[0]):
            if status[i] == 0:
                s = ti.Vector([x[i], y[i], vx[i], vy[i], alpha[i], alpha_dot[i], beta[i], beta_dot[i]])
                gam, dlt = rudder[i], sail[i]
                cs0, sn0 = half_step_rotors(i, 0, dt, omega)
                cs1, sn1 = half_step_rotors(i, 1, dt, omega)
                t0 = step0 * dt
                s0, c0 = load_phases(i, 0, t0, omega, phase)
                s1, c1 = load_phases(i, 1, t0, omega, phase)
                n = 0
                while n < n_steps:
                    t = (step0 + n) * dt
                    if n > 0 and n % WIND_RESYNC == 0:
                        s0, c0 = load_phases(i, 0, t, omega, phase)
                        s1, c1 = load_phases(i, 1, t, omega, phase)
                    # actuators slew toward their commands, then hold through the step
                    gam += ti.min(ti.max(rudder_cmd[i] - gam, -limits[2] * dt), limits[2] * dt)
                    gam = ti.min(ti.max(gam, -limits[0]), limits[0])
                    dlt += ti.min(ti.max(sail_cmd[i] - dlt, -limits[3] * dt), limits[3] * dt)
                    dlt = ti.min(ti.max(dlt, -limits[1]), limits[1])
                    # wind at t, t + dt/2, t + dt
                    w0 = wind_from_sums(i, wind_par, s0.sum(), s1.sum())
                    hs0, hc0 = rotate_phases(s0, c0, cs0, sn0)
                    hs1, hc1 = rotate_phases(s1, c1, cs1, sn1)
                    wh = wind_from_sums(i, wind_par, hs0.sum(), hs1.sum())
                    s0, c0 = rotate_phases(hs0, hc0, cs0, sn0)
                    s1, c1 = rotate_phases(hs1, hc1, cs1, sn1)
                    w1 = wind_from_sums(i, wind_par, s0.sum(), s1.sum())
                    k1 = derivative(i, boat, s, gam, dlt, w0)
                    k2 = derivative(i, boat, s + dt / 2.0 * k1, gam, dlt, wh)
                    k3 = derivative(i, boat, s + dt / 2.0 * k2, gam, dlt, wh)
                    k4 = derivative(i, boat, s + dt * k3, gam, dlt, w1)
                    new = s + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
                    finite = 1
                    for q in ti.static(range(8)):
                        if not (ti.abs(new[q]) <= 1e300):  # false for NaN and inf
                            finite = 0
                    n += 1
                    if finite == 0:
                        status[i] = 3
                        stop_time[i] = t + dt
                        break
                    s = new
                    if ti.abs(s[6]) >= PI / 2.0:
                        status[i] = 2
                        stop_time[i] = t + dt
                        break
                x[i], y[i], vx[i], vy[i] = s[0], s[1], s[2], s[3]
                alpha[i], alpha_dot[i], beta[i], beta_dot[i] = s[4], s[5], s[6], s[7]
                rudder[i], sail[i] = gam, dlt

    @ti.kernel
    def wind_series(n_steps: ti.i32, dt: float, boat_index: ti.i32, wind_par: nd2, omega: nd3, phase: nd3,
                    out: nd2):
        """The kernel's wind (recurrence) at t = 0, dt/2, dt, ... for one boat: out (2 n + 1, 2)."""
        for _ in range(1):
            i = boat_index
            cs0, sn0 = half_step_rotors(i, 0, dt, omega)
            cs1, sn1 = half_step_rotors(i, 1, dt, omega)
            s0, c0 = load_phases(i, 0, 0.0, omega, phase)
            s1, c1 = load_phases(i, 1, 0.0, omega, phase)
            for n in range(n_steps):
                if n > 0 and n % WIND_RESYNC == 0:
                    s0, c0 = load_phases(i, 0, n * dt, omega, phase)
                    s1, c1 = load_phases(i, 1, n * dt, omega, phase)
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

    return {"advance": advance, "wind_series": wind_series, "derivative": derivative,
            "rot": rot, "vec2": vec2}


def kernels() -> dict:
    """The kernel set of the current runtime, built on first use."""
    if runtime.current() is None:
        raise RuntimeError("Taichi is not initialised: call taichi_sail.runtime.init(arch, precision) first")
    key = runtime.generation
    if key not in _kernels:
        _kernels.clear()
        _kernels[key] = _build_kernels()
    return _kernels[key]


class TaichiEnsemble(Ensemble):
    """N boats on the Taichi runtime initialised by ``runtime.init`` (arch and precision)."""

    engine_name = "taichi"

    def __init__(self, setup: EnsembleSetup):
        import taichi as ti

        super().__init__(setup)
        settings = runtime.current()
        if settings is None:
            settings = runtime.init()
        self.generation = runtime.generation
        self.precision = settings["precision"]
        self.arch = settings["arch"]
        self.real = np.float64 if self.precision == "f64" else np.float32
        fp = ti.f64 if self.precision == "f64" else ti.f32
        n = self.n_boats
        init = start_state(n)
        self._arrays = {}
        for name in STATE_NAMES + ("rudder", "sail", "rudder_cmd", "sail_cmd", "stop_time"):
            self._arrays[name] = ti.ndarray(fp, shape=n)
        self._arrays["status"] = ti.ndarray(ti.i32, shape=n)
        for name in STATE_NAMES + ("rudder", "sail"):
            self._arrays[name].from_numpy(init[name].astype(self.real))
        self._arrays["rudder_cmd"].from_numpy(init["rudder"].astype(self.real))
        self._arrays["sail_cmd"].from_numpy(init["sail"].astype(self.real))
        self._arrays["stop_time"].from_numpy(np.full(n, np.nan, dtype=self.real))
        self._arrays["status"].from_numpy(np.zeros(n, dtype=np.int32))
        self._params = {}
        for name, value in (("boat", setup.boats), ("wind_par", setup.wind), ("omega", setup.omega),
                            ("phase", setup.phase), ("limits", setup.limits.as_array())):
            arr = ti.ndarray(fp, shape=value.shape)
            arr.from_numpy(np.ascontiguousarray(value, dtype=self.real))
            self._params[name] = arr

    def _check_alive(self):
        if self.generation != runtime.generation:
            raise RuntimeError("this ensemble belongs to a Taichi runtime that was reset; build a new one")

    def get(self, name: str) -> np.ndarray:
        self._check_alive()
        return self._arrays[name].to_numpy()

    def set(self, name: str, values) -> None:
        self._check_alive()
        dtype = np.int32 if name == "status" else self.real
        values = np.broadcast_to(np.asarray(values, dtype=dtype), (self.n_boats,))
        self._arrays[name].from_numpy(np.ascontiguousarray(values))

    def _advance(self, n_steps: int) -> None:
        self._check_alive()
        a, p = self._arrays, self._params
        kernels()["advance"](n_steps, self.steps_done, self.dt,
                             *(a[n] for n in STATE_NAMES), a["rudder"], a["sail"], a["rudder_cmd"], a["sail_cmd"],
                             a["status"], a["stop_time"],
                             p["boat"], p["wind_par"], p["omega"], p["phase"], p["limits"])

    def sync(self) -> None:
        import taichi as ti

        ti.sync()

    def kernel_wind_series(self, n_steps: int, boat_index: int = 0) -> np.ndarray:
        """The wind as the kernel computes it at t = 0, dt/2, ..., n dt for one boat, (2n+1, 2)."""
        import taichi as ti

        fp = ti.f64 if self.precision == "f64" else ti.f32
        out = ti.ndarray(fp, shape=(2 * n_steps + 1, 2))
        p = self._params
        kernels()["wind_series"](n_steps, self.dt, boat_index, p["wind_par"], p["omega"], p["phase"], out)
        return out.to_numpy()

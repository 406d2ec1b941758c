"""What both engines share: the ensemble set-up, actuator limits, statuses and the API.

An *ensemble* is N boats advanced together; one boat is an ensemble of one. Parameters
(``EnsembleSetup``: boat designs, wind parameters and randoms, fixed for a run), state
(one array per quantity, changed every step) and controls (commanded rudder and sail, the
actual actuator angles that slew toward them) are kept apart.

The step (both engines, identically):
1. boats whose status is not RUNNING do nothing;
2. the actual rudder and sail move toward their commands by at most rate * dt, then are
   clamped to their limits, and are held through the step;
3. one classical RK4 step of section 5, the wind evaluated at t, t + dt/2 and t + dt;
4. a non-finite new state keeps the last finite state and sets NONFINITE; |beta| >= pi/2
   sets CAPSIZED; both record the time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from .constants import START_RUDDER, START_SAIL, START_YAW
from .errors import ParameterError
from .params import BoatParams, WindParams, check_real
from .physics import BOAT_COLUMNS, STATE_NAMES, boat_table
from .wind import check_randoms, draw_randoms, frequencies_and_phases

DEFAULT_DT = 0.02
"""Default RK4 step, s. tests/test_integration.py shows halving it moves the reference
boat's 120 s position by well under 1e-6 m."""

RUNNING, ARRIVED, CAPSIZED, NONFINITE = 0, 1, 2, 3
STATUS_NAMES = {RUNNING: "running", ARRIVED: "arrived", CAPSIZED: "capsized", NONFINITE: "nonfinite"}

WIND_COLUMNS = ("mean", "std", "dir_std")


@dataclass(frozen=True)
class ActuatorLimits:
    """Rudder and sail travel and slew rates (model-decisions.md: limits the seed does not give).

    Defaults: |gamma| <= pi/4 and |delta| <= pi/2; the rudder turns at 1 rad/s (a full
    sweep in about 1.6 s, like a small-boat tiller pilot), the sail at 0.5 rad/s (a sheet winch).
    """

    rudder_max: float = math.pi / 4.0
    sail_max: float = math.pi / 2.0
    rudder_rate: float = 1.0
    sail_rate: float = 0.5

    def __post_init__(self):
        object.__setattr__(self, "rudder_max", check_real("rudder_max", self.rudder_max, 0.0, math.pi / 4.0))
        object.__setattr__(self, "sail_max", check_real("sail_max", self.sail_max, 0.0, math.pi / 2.0))
        object.__setattr__(self, "rudder_rate", check_real("rudder_rate", self.rudder_rate, 1e-6, 1e3))
        object.__setattr__(self, "sail_rate", check_real("sail_rate", self.sail_rate, 1e-6, 1e3))

    def as_array(self) -> np.ndarray:
        return np.array([self.rudder_max, self.sail_max, self.rudder_rate, self.sail_rate])


@dataclass
class EnsembleSetup:
    """Everything fixed for a run of N boats.

    Attributes
    ----------
    boats : ndarray (N, len(BOAT_COLUMNS)) derived boat quantities, SI (``physics.boat_table``)
    wind : ndarray (N, 3) wind parameters [mu_v m/s, sigma_v m/s, sigma_theta rad]
    omega, phase : ndarray (N, 2, 16) wind frequencies rad/s and phases rad, [function, k-1]
    dt : float, s
    limits : ActuatorLimits
    designs : list of the BoatParams per boat (None entries not allowed)
    """

    boats: np.ndarray
    wind: np.ndarray
    omega: np.ndarray
    phase: np.ndarray
    dt: float
    limits: ActuatorLimits
    designs: list = field(repr=False)

    @property
    def n_boats(self) -> int:
        return self.boats.shape[0]

    @classmethod
    def build(cls, n_boats: int = 1, boats: BoatParams | Sequence[BoatParams] | None = None,
              wind: WindParams | Sequence[WindParams] | None = None, seed: int = 0,
              randoms=None, dt: float = DEFAULT_DT, limits: ActuatorLimits | None = None) -> EnsembleSetup:
        """Set up ``n_boats`` boats.

        ``boats`` and ``wind`` are one value for all or a sequence with one per boat;
        ``randoms`` (2, 2, 16) or (N, 2, 2, 16) overrides the ones drawn from ``seed``.
        """
        if isinstance(n_boats, bool) or not isinstance(n_boats, (int, np.integer)) or not (1 <= n_boats <= 10**8):
            raise ParameterError("boats", n_boats, "an integer in [1, 100000000]")
        boats = BoatParams() if boats is None else boats
        designs = [boats] * n_boats if isinstance(boats, BoatParams) else list(boats)
        wind = WindParams() if wind is None else wind
        winds = [wind] * n_boats if isinstance(wind, WindParams) else list(wind)
        if len(designs) != n_boats or len(winds) != n_boats:
            raise ParameterError("boats", n_boats, "one boat design and one wind per boat")
        dt = check_real("dt", dt, 1e-5, 1.0)
        if randoms is None:
            r = draw_randoms(seed, n_boats)
        else:
            r = check_randoms(randoms, n_boats)
            if r.shape[0] == 1 and n_boats > 1:
                r = np.broadcast_to(r, (n_boats, *r.shape[1:]))
        omega, phase = frequencies_and_phases(r)
        if isinstance(wind, WindParams):
            wind_table = np.broadcast_to(np.array([wind.mean, wind.std, wind.dir_std]), (n_boats, 3)).copy()
        else:
            wind_table = np.array([[w.mean, w.std, w.dir_std] for w in winds], dtype=np.float64)
        return cls(boats=boat_table(designs), wind=wind_table, omega=np.ascontiguousarray(omega),
                   phase=np.ascontiguousarray(phase), dt=dt, limits=limits or ActuatorLimits(),
                   designs=designs)


def start_state(n_boats: int) -> dict[str, np.ndarray]:
    """The seed's starting values (section 3.1) for N boats, float64 arrays (N,)."""
    state = {name: np.zeros(n_boats) for name in STATE_NAMES}
    state["alpha"][:] = START_YAW
    state["rudder"] = np.full(n_boats, START_RUDDER)
    state["sail"] = np.full(n_boats, START_SAIL)
    return state


class Ensemble:
    """Common API of the engines.

    Attributes read through ``state()``/``get()``: the 8 state quantities (``STATE_NAMES``,
    each (N,), SI, world frame), ``rudder`` and ``sail`` (actual angles, rad), their commands
    ``rudder_cmd``/``sail_cmd``, ``status`` (N,) int and ``stop_time`` (N,) s (time at which
    a boat stopped running, NaN while running). ``t`` is the simulated time, s.
    """

    engine_name = "base"
    QUANTITIES = STATE_NAMES + ("rudder", "sail", "rudder_cmd", "sail_cmd")

    def __init__(self, setup: EnsembleSetup):
        self.setup = setup
        self.n_boats = setup.n_boats
        self.dt = setup.dt
        self.t = 0.0
        self.steps_done = 0

    # --- to be provided by engines ---
    def _advance(self, n_steps: int) -> None:
        raise NotImplementedError

    def get(self, name: str) -> np.ndarray:
        raise NotImplementedError

    def set(self, name: str, values) -> None:
        raise NotImplementedError

    # --- shared ---
    def advance(self, n_steps: int = 1) -> None:
        """Advance every running boat by ``n_steps`` RK4 steps of ``dt``."""
        if isinstance(n_steps, bool) or not isinstance(n_steps, (int, np.integer)) or n_steps < 0:
            raise ParameterError("n_steps", n_steps, "a non-negative integer")
        if n_steps:
            self._advance(int(n_steps))
            self.steps_done += int(n_steps)
            self.t = self.steps_done * self.dt

    def command(self, rudder=None, sail=None) -> None:
        """Set commanded rudder and/or sail angles, rad (scalar or (N,)), clamped to the limits."""
        lim = self.setup.limits
        if rudder is not None:
            self.set("rudder_cmd", np.clip(np.broadcast_to(np.asarray(rudder, float), (self.n_boats,)),
                                           -lim.rudder_max, lim.rudder_max))
        if sail is not None:
            self.set("sail_cmd", np.clip(np.broadcast_to(np.asarray(sail, float), (self.n_boats,)),
                                         -lim.sail_max, lim.sail_max))

    def state(self) -> np.ndarray:
        """The state as an (N, 8) float64 array in ``STATE_NAMES`` order."""
        return np.stack([self.get(n).astype(np.float64) for n in STATE_NAMES], axis=1)

    def snapshot(self) -> dict[str, np.ndarray]:
        """Copies of every per-boat quantity, plus status and stop_time."""
        out = {n: self.get(n).astype(np.float64) for n in self.QUANTITIES}
        out["status"] = self.get("status").astype(np.int32)
        out["stop_time"] = self.get("stop_time").astype(np.float64)
        return out

    def wind_at(self, t: float | None = None) -> np.ndarray:
        """True wind velocity of every boat at time t (default now), (N, 2) m/s, world frame."""
        from .wind import wind_velocity

        s = self.setup
        t = self.t if t is None else t
        return wind_velocity(t, s.omega, s.phase, s.wind[:, 0], s.wind[:, 1], s.wind[:, 2])

    def boat_column(self, name: str) -> np.ndarray:
        return self.setup.boats[:, BOAT_COLUMNS.index(name)]

"""``SailboatEnv``: one boat as a Gymnasium environment (an ensemble of one on the batch engine).

Spaces, reward and episode rules: ``taichi_sail.envs.fleet`` and docs/envs.md.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from taichi_sail.envs.fleet import EnvConfig, Fleet
from taichi_sail.errors import ParameterError

RENDER_MODES = ("rgb_array",)


def observation_space(config: EnvConfig) -> spaces.Box:
    """The observation Box of one boat: ``config.fields`` in order, float32, with their bounds."""
    low = np.array([f[1] for f in config.fields], dtype=np.float32)
    high = np.array([f[2] for f in config.fields], dtype=np.float32)
    return spaces.Box(low, high, dtype=np.float32)


def action_space() -> spaces.Box:
    """(rudder, sail) commands in [-1, 1], scaled to |gamma| <= pi/4 and |delta| <= pi/2."""
    return spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)


class SailboatEnv(gym.Env):
    """One sailboat sailing to a target; options as ``EnvConfig`` (docs/envs.md).

    ``reset(seed=s)`` makes the episodes that follow reproducible: each draws its wind
    realization, wind parameters, target and (with ``boat_ranges``) design from the env's
    generator. One step holds the commands for ``control_dt`` seconds of RK4 substeps.
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 5}

    def __init__(self, render_mode: str | None = None, **options):
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ParameterError("render_mode", render_mode, "None or one of " + ", ".join(RENDER_MODES))
        self.config = EnvConfig.from_options(**options)  # everything is checked before the engine is built
        self.render_mode = render_mode
        self.observation_space = observation_space(self.config)
        self.action_space = action_space()
        self.metadata = {**self.metadata, "render_fps": max(1, round(1.0 / self.config.control_dt))}
        self.fleet = Fleet(self.config, 1)
        self._lanes = np.zeros(1, dtype=np.int32)
        self._track: list[tuple[float, float]] = []

    @property
    def ensemble(self):
        """The engine's ensemble of one (read-only use: ``get``, ``boat_time``, ``wind_at``)."""
        return self.fleet.ensemble

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.fleet.restart(self._lanes, [self.np_random])
        self._track = [(0.0, 0.0)]
        return self.fleet.observe()[0], self._info()

    def step(self, action):
        a = self.fleet.check_actions(action, self.action_space.shape)
        reward, terminated, truncated = self.fleet.advance(a)
        obs = self.fleet.observe()[0]
        if self.render_mode is not None:
            e = self.fleet.ensemble
            self._track.append((float(e.get("x")[0]), float(e.get("y")[0])))
        return obs, float(reward[0]), bool(terminated[0]), bool(truncated[0]), self._info()

    def _info(self) -> dict:
        from taichi_sail.engines.api import STATUS_NAMES

        info = {k: v[0].item() for k, v in self.fleet.lane_info().items()}
        info["status"] = STATUS_NAMES[info["status"]]
        return info

    def render(self):
        """``rgb_array``: the top view (taichi_sail.render.views.top_view) as (H, W, 3) uint8."""
        if self.render_mode is None:
            return None
        from taichi_sail.render.views import svg_to_rgb_array, top_view

        e = self.fleet.ensemble
        state = {n: float(e.get(n)[0]) for n in ("x", "y", "alpha", "beta", "rudder", "sail")}
        episode = self.fleet.episodes[0]
        design = episode.design if episode is not None else self.config.boat
        target = (float(self.fleet.target_x[0]), float(self.fleet.target_y[0]))
        svg = top_view(design, state, target=target, track=self._track,
                       wind=(float(e.get("wind_x")[0]), float(e.get("wind_y")[0])),
                       arrival_radius=self.config.arrival_radius)
        return svg_to_rgb_array(svg)

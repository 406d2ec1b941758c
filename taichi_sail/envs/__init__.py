"""Reinforcement-learning environments on the batch engine (Gymnasium API); docs/envs.md.

Importing this package registers ``taichi_sail/Sailboat-v0``::

    import gymnasium as gym
    import taichi_sail.envs  # noqa: F401

    env = gym.make("taichi_sail/Sailboat-v0", wind_mean=(6, 9))
    envs = gym.make_vec("taichi_sail/Sailboat-v0", num_envs=1000, vectorization_mode="vector_entry_point")
"""

from gymnasium.envs.registration import register, registry

from taichi_sail.envs.fleet import OBSERVATION_FIELDS, PRIVILEGED_FIELDS, EnvConfig, draw_episode
from taichi_sail.envs.sailboat import SailboatEnv
from taichi_sail.envs.vector import SailboatVectorEnv

ENV_ID = "taichi_sail/Sailboat-v0"

if ENV_ID not in registry:
    register(id=ENV_ID, entry_point="taichi_sail.envs.sailboat:SailboatEnv",
             vector_entry_point="taichi_sail.envs.vector:SailboatVectorEnv")

__all__ = ["ENV_ID", "EnvConfig", "SailboatEnv", "SailboatVectorEnv", "OBSERVATION_FIELDS", "PRIVILEGED_FIELDS",
           "draw_episode"]

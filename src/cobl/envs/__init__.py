"""Gymnasium environments over :mod:`cobl.sim`; importing this package registers them.

    import gymnasium as gym
    import cobl.envs  # noqa: F401  (or gym.make("cobl.envs:cobl/CrowdNav-v0"))
    env = gym.make("cobl/CrowdNav-v0", scene="circle", humans="orca", people=10)
"""

from cobl.extras import check_installed

check_installed("gymnasium")

from gymnasium.envs.registration import register, registry  # noqa: E402

from cobl.envs.crowd_nav import ControllerPolicy, CrowdNavEnv  # noqa: E402

ENV_ID = "cobl/CrowdNav-v0"

if ENV_ID not in registry:
    register(id=ENV_ID, entry_point="cobl.envs.crowd_nav:CrowdNavEnv")

__all__ = ["ENV_ID", "ControllerPolicy", "CrowdNavEnv"]

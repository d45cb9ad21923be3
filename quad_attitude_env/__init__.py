"""quad-attitude: a Gymnasium testbed for quadrotor attitude control.

Importing the package registers ``QuadAttitude-v0`` (``gym.make("QuadAttitude-v0", scenario=...)``);
``gym.make("quad_attitude_env:QuadAttitude-v0")`` imports it for you. The batched
:class:`QuadAttitudeVectorEnv` is its ``vector_entry_point``
(``gym.make_vec("QuadAttitude-v0", num_envs=1024, vectorization_mode="vector_entry_point")``).
"""

from gymnasium.envs.registration import register, registry

from .env import QuadAttitudeEnv
from .params import QuadParams
from .scenarios import SCENARIOS, Scenario, make_scenario
from .task import OBS_DIM, OBS_SLICES
from .vector_env import QuadAttitudeVectorEnv

__version__ = "0.1.0"
ENV_ID = "QuadAttitude-v0"

if ENV_ID not in registry:
    register(
        id=ENV_ID,
        entry_point="quad_attitude_env.env:QuadAttitudeEnv",
        vector_entry_point="quad_attitude_env.vector_env:QuadAttitudeVectorEnv",
    )

__all__ = [
    "ENV_ID",
    "OBS_DIM",
    "OBS_SLICES",
    "SCENARIOS",
    "QuadAttitudeEnv",
    "QuadAttitudeVectorEnv",
    "QuadParams",
    "Scenario",
    "make_scenario",
    "__version__",
]

"""jaxarm: a planar 3-link, 9-muscle Hill-type arm (Tahara et al. 2006 geometry) as pure JAX functions.

Every function takes the static model `ArmParams` first, is written for one arm, and works under `jit`,
`vmap` and `grad` in float32 and float64. SI units throughout. `jaxarm.plot` (matplotlib) is imported on
first use only.
"""

import importlib

from jaxarm.dynamics import (
    ArmState,
    activation_rate,
    control_step,
    coriolis,
    joint_acceleration,
    joint_damping_and_limit_torques,
    joint_limits,
    joint_torques,
    mass_matrix,
    rest_state,
    rollout,
    state_derivative,
    step,
)
from jaxarm.kinematics import endpoint, endpoint_jacobian, joint_positions
from jaxarm.muscles import (
    active_force_gain,
    fiber_state,
    force_length,
    force_velocity,
    moment_arms,
    muscle_attachment_points,
    muscle_forces,
    muscle_lengths,
    passive_force,
    passive_muscle_force,
    with_operating_point,
)
from jaxarm.params import INTEGRATORS, MUSCLE_NAMES, ArmParams, default_params
from jaxarm.workspace import distance_to_workspace, posture_bounds, sample_workspace, spread_targets

__all__ = [
    "ArmParams", "ArmState", "INTEGRATORS", "MUSCLE_NAMES", "active_force_gain", "activation_rate",
    "control_step", "coriolis", "default_params", "distance_to_workspace", "endpoint", "endpoint_jacobian", "fiber_state",
    "force_length", "force_velocity", "joint_acceleration", "joint_damping_and_limit_torques",
    "joint_limits", "joint_positions", "joint_torques", "mass_matrix", "moment_arms",
    "muscle_attachment_points", "muscle_forces", "muscle_lengths", "passive_force", "passive_muscle_force",
    "posture_bounds", "rest_state", "rollout", "sample_workspace", "spread_targets", "state_derivative",
    "step", "with_operating_point",
]


def __getattr__(name):
    if name == "plot":
        return importlib.import_module("jaxarm.plot")
    raise AttributeError(f"module 'jaxarm' has no attribute {name!r}")

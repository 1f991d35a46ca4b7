"""The classical reference controller: damped least-squares joint step -> PD computed torque -> static
optimisation of the activations (bounded least squares), in JAX, for one arm (vmap for batches).

It is the anchor every learned controller is compared with (docs/reach_design.md §2) and the teacher of the
Angle-Activation training set of the working design (`experiments.datasets.angle_activation_working`).

1. Position-Angle stage, `dls_step`: dtheta = J^T (J J^T + lambda^2 I)^-1 (target - hand), scaled down so
   that max_j |dtheta_j| <= max_step_rad (5 deg, the paper's per-step limit). lambda = damping_m.
2. Angle-Activation stage, `classical_activation`: the desired joint torque of a PD computed-torque law
   tau = M(theta) (Kp dtheta - Kd omega) + h(theta, omega), then the activations a in [floor, 1] that make
   the muscles produce it: with muscle torque A a + tau_0 (A = r^T diag(F_max f_L f_V), tau_0 = passive
   muscle torques + joint damping + soft stops, all at the current state),
       minimise || (A a - (tau - tau_0)) / s ||^2 + regularisation ||a||^2,  floor <= a <= 1,
   s_j = sum_i |A_ji| (each joint's residual relative to its available active torque), solved by FISTA
   with a fixed number of iterations. The excitation is set to the optimised activation (no compensation
   of the activation lag).

Gains: Kp = omega_n^2, Kd = 2 zeta omega_n. `DEFAULT_GAINS` were tuned on tuning targets separate from
every evaluation set (experiments/studies/tune_reference.py, results in its docstring).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

import jaxarm
from experiments.control import Policy

MAX_STEP_RAD = math.radians(5.0)  # the paper's limit on a joint rotation per control step
DLS_DAMPING_M = 0.02


class Gains(NamedTuple):
    """Settings of the classical Angle-Activation stage (all traced, so changing them does not recompile).

    kp_per_s2: Kp (1/s^2); kd_per_s: Kd (1/s); activation_floor: lower bound of every activation
    (co-contraction; 0 = none); regularisation: weight of ||a||^2 against the normalised torque residual.
    """

    kp_per_s2: float = 225.0
    kd_per_s: float = 21.0
    activation_floor: float = 0.0
    regularisation: float = 1e-3


DEFAULT_GAINS = Gains()
DEFAULT_ITERATIONS = 300  # FISTA iterations of the static optimisation


def dls_step(p, theta, target_xy, max_step_rad=MAX_STEP_RAD, damping_m=DLS_DAMPING_M):
    """Damped least-squares joint step (3,) in rad towards `target_xy` (2,) m, with max |step| <= max_step_rad."""
    theta = jnp.asarray(theta, p.dtype)
    error = jnp.asarray(target_xy, p.dtype) - jaxarm.endpoint(p, theta)
    jac = jaxarm.endpoint_jacobian(p, theta)
    gram = jac @ jac.T + jnp.square(damping_m) * jnp.eye(2, dtype=p.dtype)
    # 2x2 solve in closed form (cheaper than an LU under vmap)
    det = gram[0, 0] * gram[1, 1] - gram[0, 1] * gram[1, 0]
    solved = jnp.stack([gram[1, 1] * error[0] - gram[0, 1] * error[1],
                        gram[0, 0] * error[1] - gram[1, 0] * error[0]]) / det
    step = jac.T @ solved
    largest = jnp.max(jnp.abs(step))
    return step * jnp.minimum(1.0, max_step_rad / jnp.maximum(largest, 1e-12))


def muscle_torque_model(p, theta, omega):
    """(A (3, 9), tau_0 (3,)): the joint torque at activation a is A a + tau_0 (N m), at this (theta, omega).

    A = r^T diag(F_max f_L f_V); tau_0 = r^T F_passive + joint damping + soft stops.
    """
    arms = jaxarm.moment_arms(p, theta)  # (9, 3)
    l_norm, v_norm = jaxarm.fiber_state(p, theta, omega)
    gain = p.max_isometric_force_n * jaxarm.force_length(l_norm) * jaxarm.force_velocity(v_norm)
    passive = p.max_isometric_force_n * jaxarm.passive_force(l_norm)
    other = jaxarm.joint_damping_and_limit_torques(p, theta, omega)
    return arms.T * gain[None, :], arms.T @ passive + other


def desired_torque(p, theta, omega, dtheta, kp_per_s2, kd_per_s):
    """PD computed torque (3,) N m: M(theta) (Kp dtheta - Kd omega) + h(theta, omega)."""
    acceleration = kp_per_s2 * dtheta - kd_per_s * omega
    return jaxarm.mass_matrix(p, theta) @ acceleration + jaxarm.coriolis(p, theta, omega)


def static_optimisation(matrix, torque, lower, upper=1.0, regularisation=1e-3, iterations=DEFAULT_ITERATIONS):
    """argmin_a ||(matrix a - torque) / s||^2 + regularisation ||a||^2 with lower <= a <= upper, by FISTA.

    matrix (3, M), torque (3,), s_j = sum_i |matrix_ji|. Fixed iteration count (jit-friendly); the step is
    1 / L with L the largest eigenvalue of the normalised Hessian. Returns a (M,).
    """
    scale = jnp.sum(jnp.abs(matrix), axis=1) + 1e-9
    a_mat = matrix / scale[:, None]
    b_vec = torque / scale
    hessian = a_mat.T @ a_mat + regularisation * jnp.eye(matrix.shape[1], dtype=matrix.dtype)
    linear = a_mat.T @ b_vec
    lipschitz = jnp.linalg.eigvalsh(a_mat @ a_mat.T)[-1] + regularisation
    lower = jnp.broadcast_to(jnp.asarray(lower, matrix.dtype), linear.shape)
    upper = jnp.broadcast_to(jnp.asarray(upper, matrix.dtype), linear.shape)

    def iteration(carry, _):
        x, y, t = carry
        x_new = jnp.clip(y - (hessian @ y - linear) / lipschitz, lower, upper)
        t_new = 0.5 * (1.0 + jnp.sqrt(1.0 + 4.0 * t * t))
        y_new = x_new + ((t - 1.0) / t_new) * (x_new - x)
        return (x_new, y_new, t_new), None

    start = lower
    (x, _, _), _ = jax.lax.scan(iteration, (start, start, jnp.ones((), matrix.dtype)), None, length=iterations)
    return x


def classical_activation(p, theta, omega, dtheta, gains: Gains = DEFAULT_GAINS,
                         iterations: int = DEFAULT_ITERATIONS):
    """Excitation (9,) of the classical Angle-Activation stage for joint step `dtheta` (3,) rad at state
    (theta (3,) rad, omega (3,) rad/s): PD computed torque, then static optimisation (module docstring)."""
    theta = jnp.asarray(theta, p.dtype)
    omega = jnp.asarray(omega, p.dtype)
    dtheta = jnp.asarray(dtheta, p.dtype)
    matrix, tau_0 = muscle_torque_model(p, theta, omega)
    tau = desired_torque(p, theta, omega, dtheta, gains.kp_per_s2, gains.kd_per_s)
    return static_optimisation(matrix, tau - tau_0, gains.activation_floor, 1.0, gains.regularisation,
                               iterations)


# ---------------------------------------------------------------------------------------------------------
# As policies of the MSAP loop (experiments.control)
# ---------------------------------------------------------------------------------------------------------


def _dls_apply(config, params, obs):
    p, max_step_rad, damping_m = params
    return dls_step(p, obs.theta, obs.target, max_step_rad, damping_m)


def _classical_apply(iterations, params, obs, dtheta):
    p, gains = params
    return classical_activation(p, obs.theta, obs.omega, dtheta, gains, iterations)


def dls_policy(p, max_step_rad=MAX_STEP_RAD, damping_m=DLS_DAMPING_M) -> Policy:
    """The damped least-squares Position-Angle stage as a `Policy`."""
    return Policy(_dls_apply, None, (p, jnp.asarray(max_step_rad, p.dtype), jnp.asarray(damping_m, p.dtype)))


def classical_policy(p, gains: Gains = DEFAULT_GAINS, iterations: int = DEFAULT_ITERATIONS) -> Policy:
    """The classical PD + static-optimisation Angle-Activation stage as a `Policy`."""
    gains = Gains(*(jnp.asarray(g, p.dtype) for g in gains))
    return Policy(_classical_apply, int(iterations), (p, gains))


def reference_controller(p, gains: Gains = DEFAULT_GAINS, max_step_rad=MAX_STEP_RAD, damping_m=DLS_DAMPING_M,
                         iterations: int = DEFAULT_ITERATIONS) -> tuple[Policy, Policy]:
    """(position_angle, angle_activation) policies of the full reference controller, for `run_reaches`."""
    return dls_policy(p, max_step_rad, damping_m), classical_policy(p, gains, iterations)

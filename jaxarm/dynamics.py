"""Arm state, rigid-body dynamics and time integration (arm_model.md §3, E12-E18).

Horizontal plane, no gravity: M(theta) theta'' + h(theta, theta') = tau, with tau = muscle torques - joint
damping + soft joint stops. Activation follows the smooth first-order law of De Groote et al. 2016.
A physics `step` (semi-implicit Euler at 1 ms or RK4 at 2 ms) advances (theta, omega, activation);
`control_step` holds an excitation for `substeps` physics steps; `rollout` scans control steps.
Excitations are clipped to [0, 1] and activations kept in [0, 1].
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxarm._checks import as_array, as_matrix_rows
from jaxarm.muscles import hill_forces, normalise_fibers, path_geometry


class ArmState(NamedTuple):
    """theta (3,) joint angles in rad, omega (3,) joint velocities in rad/s, activation (9,) in [0, 1]."""

    theta: jax.Array
    omega: jax.Array
    activation: jax.Array


def checked_state(p, state):
    """`state` with each field as a `p.dtype` array of its shape, or a ValueError naming the field."""
    return ArmState(
        as_array("state.theta", state.theta, (3,), p.dtype),
        as_array("state.omega", state.omega, (3,), p.dtype),
        as_array("state.activation", state.activation, (9,), p.dtype),
    )


def rest_state(p, theta=None):
    """The arm at rest (omega = 0, activation = 0) at `theta` (3,) rad, by default the reference posture."""
    theta = p.reference_posture_rad if theta is None else as_array("theta", theta, (3,), p.dtype)
    return ArmState(theta, jnp.zeros(3, p.dtype), jnp.zeros(9, p.dtype))


def joint_limits(p):
    """(lower (3,), upper (3,)) ends of the range of motion in rad, where the soft stops start."""
    return p.joint_lower_rad, p.joint_upper_rad


def _mass_entries(p, theta):
    """The six distinct entries (m11, m12, m13, m22, m23, m33) of the mass matrix (E15), kg m^2."""
    l1, l2, _ = (p.link_lengths_m[k] for k in range(3))
    c1, c2, c3 = (p.com_distances_m[k] for k in range(3))
    m1, m2, m3 = (p.link_masses_kg[k] for k in range(3))
    i1, i2, i3 = (p.link_inertias_kgm2[k] for k in range(3))
    cos2, cos3, cos23 = jnp.cos(theta[1]), jnp.cos(theta[2]), jnp.cos(theta[1] + theta[2])
    m33 = i3 + m3 * c3 * c3
    m23 = m33 + m3 * l2 * c3 * cos3
    m22 = i2 + m2 * c2 * c2 + i3 + m3 * (l2 * l2 + c3 * c3 + 2.0 * l2 * c3 * cos3)
    m13 = m23 + m3 * l1 * c3 * cos23
    m12 = m22 + m2 * l1 * c2 * cos2 + m3 * (l1 * l2 * cos2 + l1 * c3 * cos23)
    m11 = (i1 + m1 * c1 * c1 + i2 + m2 * (l1 * l1 + c2 * c2 + 2.0 * l1 * c2 * cos2) + i3
           + m3 * (l1 * l1 + l2 * l2 + c3 * c3 + 2.0 * l1 * l2 * cos2 + 2.0 * l1 * c3 * cos23
                   + 2.0 * l2 * c3 * cos3))
    return m11, m12, m13, m22, m23, m33


def mass_matrix(p, theta):
    """Joint-space mass matrix M(theta), (3, 3) in kg m^2, symmetric positive definite (E15)."""
    theta = as_array("theta", theta, (3,), p.dtype)
    m11, m12, m13, m22, m23, m33 = _mass_entries(p, theta)
    return jnp.stack([jnp.stack([m11, m12, m13]), jnp.stack([m12, m22, m23]), jnp.stack([m13, m23, m33])])


def _solve_mass(entries, rhs):
    """M^-1 rhs for the symmetric 3x3 M given by its entries, by the adjugate (no LU, no pivoting)."""
    a, b, c, d, e, f = entries
    cof_a, cof_b, cof_c = d * f - e * e, c * e - b * f, b * e - c * d
    cof_d, cof_e, cof_f = a * f - c * c, b * c - a * e, a * d - b * b
    inv_det = 1.0 / (a * cof_a + b * cof_b + c * cof_c)
    x, y, z = rhs[0], rhs[1], rhs[2]
    return inv_det * jnp.stack([cof_a * x + cof_b * y + cof_c * z,
                                cof_b * x + cof_d * y + cof_e * z,
                                cof_c * x + cof_e * y + cof_f * z])


def _coriolis(p, theta, omega):
    l1, l2 = p.link_lengths_m[0], p.link_lengths_m[1]
    c2, c3 = p.com_distances_m[1], p.com_distances_m[2]
    m2, m3 = p.link_masses_kg[1], p.link_masses_kg[2]
    alpha = (m2 * c2 + m3 * l2) * l1 * jnp.sin(theta[1])
    beta = m3 * c3 * l1 * jnp.sin(theta[1] + theta[2])
    gamma = m3 * c3 * l2 * jnp.sin(theta[2])
    w1, w2, w3 = omega[0], omega[1], omega[2]
    wrist_terms = 2.0 * w1 * w3 + 2.0 * w2 * w3 + w3 * w3
    return jnp.stack([
        -(alpha + beta) * (2.0 * w1 * w2 + w2 * w2) - (beta + gamma) * wrist_terms,
        (alpha + beta) * w1 * w1 - gamma * wrist_terms,
        beta * w1 * w1 + gamma * (w1 + w2) ** 2,
    ])


def coriolis(p, theta, omega):
    """Coriolis and centrifugal torques h(theta, omega), (3,) in N m (E16): M theta'' + h = tau."""
    theta = as_array("theta", theta, (3,), p.dtype)
    omega = as_array("omega", omega, (3,), p.dtype)
    return _coriolis(p, theta, omega)


def _damping_and_limits(p, theta, omega):
    below = jnp.maximum(p.joint_lower_rad - theta, 0.0)
    above = jnp.maximum(theta - p.joint_upper_rad, 0.0)
    stop = p.limit_stiffness_nm_per_rad2 * (below * below - above * above)
    stop_damping = p.limit_damping_nms_per_rad2 * (below + above) * omega
    return stop - stop_damping - p.joint_damping_nms_per_rad * omega


def joint_damping_and_limit_torques(p, theta, omega):
    """Non-muscle joint torques (3,), N m: viscous damping -B omega plus the soft stops (E14).

    Stops: k_lim ((lower - theta)+^2 - (theta - upper)+^2) - d_lim ((lower - theta)+ + (theta - upper)+) omega,
    zero inside the range of motion.
    """
    theta = as_array("theta", theta, (3,), p.dtype)
    omega = as_array("omega", omega, (3,), p.dtype)
    return _damping_and_limits(p, theta, omega)


def _muscle_forces_and_torques(p, theta, omega, activation):
    _, _, lengths, dl_dtheta = path_geometry(p, theta)
    l_norm, v_norm = normalise_fibers(p, lengths, dl_dtheta, omega)
    forces = hill_forces(p, l_norm, v_norm, activation)
    # tau_j = sum_i r_ij F_i with r = -dl/dtheta, written as a product-sum so it fuses under vmap.
    return forces, -jnp.sum(dl_dtheta * forces[:, None], axis=0)


def _joint_torques(p, state):
    _, muscle_torque = _muscle_forces_and_torques(p, state.theta, state.omega, state.activation)
    return muscle_torque + _damping_and_limits(p, state.theta, state.omega)


def joint_torques(p, state):
    """Total joint torques (3,), N m: muscle torques r^T F plus damping and soft stops."""
    return _joint_torques(p, checked_state(p, state))


def _joint_acceleration(p, theta, omega, torque):
    return _solve_mass(_mass_entries(p, theta), torque - _coriolis(p, theta, omega))


def joint_acceleration(p, theta, omega, torque):
    """Forward dynamics theta'' = M^-1 (torque - h), (3,) in rad/s^2, for joint torques (3,) in N m."""
    theta = as_array("theta", theta, (3,), p.dtype)
    omega = as_array("omega", omega, (3,), p.dtype)
    torque = as_array("torque", torque, (3,), p.dtype)
    return _joint_acceleration(p, theta, omega, torque)


def _activation_rate(p, activation, excitation):
    factor = 0.5 + 1.5 * activation
    gap = excitation - activation
    switch = 0.5 * jnp.tanh(p.activation_smoothness * gap)
    return ((switch + 0.5) / (p.activation_time_constant_s * factor)
            + (0.5 - switch) * factor / p.deactivation_time_constant_s) * gap


def activation_rate(p, activation, excitation):
    """da/dt (9,) in 1/s (E12): rises with tau_act (0.5 + 1.5 a), falls with tau_deact / (0.5 + 1.5 a).

    excitation (9,) is clipped to [0, 1].
    """
    activation = as_array("activation", activation, (9,), p.dtype)
    excitation = jnp.clip(as_array("excitation", excitation, (9,), p.dtype), 0.0, 1.0)
    return _activation_rate(p, activation, excitation)


def _derivative(p, state, excitation):
    _, muscle_torque = _muscle_forces_and_torques(p, state.theta, state.omega, state.activation)
    torque = muscle_torque + _damping_and_limits(p, state.theta, state.omega)
    acceleration = _joint_acceleration(p, state.theta, state.omega, torque)
    return ArmState(state.omega, acceleration, _activation_rate(p, state.activation, excitation))


def state_derivative(p, state, excitation):
    """Time derivative of the state as an `ArmState` (omega rad/s, theta'' rad/s^2, da/dt 1/s).

    excitation (9,) is clipped to [0, 1].
    """
    state = checked_state(p, state)
    excitation = jnp.clip(as_array("excitation", excitation, (9,), p.dtype), 0.0, 1.0)
    return _derivative(p, state, excitation)


def _semi_implicit_euler(p, state, excitation, dt):
    rate = _derivative(p, state, excitation)
    omega = state.omega + dt * rate.omega
    return ArmState(state.theta + dt * omega, omega, state.activation + dt * rate.activation)


def _rk4(p, state, excitation, dt):
    def moved(base, rate, h):
        return jax.tree.map(lambda x, dx: x + h * dx, base, rate)

    k1 = _derivative(p, state, excitation)
    k2 = _derivative(p, moved(state, k1, 0.5 * dt), excitation)
    k3 = _derivative(p, moved(state, k2, 0.5 * dt), excitation)
    k4 = _derivative(p, moved(state, k3, dt), excitation)
    rate = jax.tree.map(lambda a, b, c, d: (a + 2.0 * b + 2.0 * c + d) / 6.0, k1, k2, k3, k4)
    return moved(state, rate, dt)


_INTEGRATE = {"semi_implicit_euler": _semi_implicit_euler, "rk4": _rk4}


def _step(p, state, excitation, dt):
    new = _INTEGRATE[p.integrator](p, state, excitation, dt)
    return new._replace(activation=jnp.clip(new.activation, 0.0, 1.0))


def step(p, state, excitation, dt=None):
    """One physics step of `dt` s (default `p.physics_dt_s`) with `p.integrator`; returns the new ArmState.

    excitation (9,) is clipped to [0, 1]; the new activation is clipped to [0, 1].
    """
    state = checked_state(p, state)
    excitation = jnp.clip(as_array("excitation", excitation, (9,), p.dtype), 0.0, 1.0)
    dt = p.physics_dt_s if dt is None else jnp.asarray(dt, p.dtype)
    return _step(p, state, excitation, dt)


def _control_step(p, state, excitation):
    def substep(current, _):
        return _step(p, current, excitation, p.physics_dt_s), None

    return jax.lax.scan(substep, state, None, length=p.substeps)[0]


def control_step(p, state, excitation):
    """`p.substeps` physics steps (default 50 x 1 ms) with `excitation` (9,) held; returns the new ArmState."""
    state = checked_state(p, state)
    excitation = jnp.clip(as_array("excitation", excitation, (9,), p.dtype), 0.0, 1.0)
    return _control_step(p, state, excitation)


def rollout(p, state, excitations):
    """Control steps for each row of `excitations` (T, 9); returns the ArmState after each, fields (T, ...)."""
    state = checked_state(p, state)
    excitations = jnp.clip(as_matrix_rows("excitations", excitations, (9,), p.dtype), 0.0, 1.0)

    def one(current, excitation):
        new = _control_step(p, current, excitation)
        return new, new

    return jax.lax.scan(one, state, excitations)[1]

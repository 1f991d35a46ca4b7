"""Arm state, rigid-body dynamics and time integration (docs/arm_model.md §3, E12-E18).

Horizontal plane, no gravity: M(theta) theta'' + h(theta, omega) = tau, with tau = muscle torques - joint
damping + soft joint stops. Activation follows the smooth first-order law of De Groote et al. 2016.
A physics `step` (semi-implicit Euler at 1 ms or RK4 at 2 ms) advances (theta, omega, activation);
`control_step` holds an excitation for `substeps` physics steps; `rollout` scans control steps.
Excitations are clipped to [0, 1] and activations kept in [0, 1].

Inside a step, joint quantities are tuples of 3 scalars rather than (3,) arrays, and the posture travels with
its cosines and sines (`kinematics.Posture`): under `vmap` every operation is then elementwise over the
batch, without stacking, slicing, small reductions or recomputed trigonometry, which XLA:CPU compiles into
fast loops (experiments/bench/arm_throughput.py measures it).
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxarm._checks import as_array, as_matrix_rows
from jaxarm.kinematics import posture, relative_trig
from jaxarm.muscles import fibers, hill_force, muscle_paths, spanned_joints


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


def _checked_excitation(p, excitation):
    return jnp.clip(as_array("excitation", excitation, (9,), p.dtype), 0.0, 1.0)


def _split(vector):
    return tuple(vector[k] for k in range(3))


def _unpack(state):
    """The integrators' form of a checked state: theta a `Posture`, omega a 3-tuple."""
    return ArmState(posture(state.theta), _split(state.omega), state.activation)


def _pack(state):
    return ArmState(jnp.stack(state.theta.theta), jnp.stack(state.omega), state.activation)


def rest_state(p, theta=None):
    """The arm at rest (omega = 0, activation = 0) at `theta` (3,) rad, by default the reference posture."""
    theta = p.reference_posture_rad if theta is None else as_array("theta", theta, (3,), p.dtype)
    return ArmState(theta, jnp.zeros(3, p.dtype), jnp.zeros(9, p.dtype))


def joint_limits(p):
    """(lower (3,), upper (3,)) ends of the range of motion in rad, where the soft stops start."""
    return p.joint_lower_rad, p.joint_upper_rad


def _mass_entries(p, pose):
    """The six distinct entries (m11, m12, m13, m22, m23, m33) of the mass matrix (E15), kg m^2."""
    l1, l2 = p.link_lengths_m[0], p.link_lengths_m[1]
    c1, c2, c3 = _split(p.com_distances_m)
    m1, m2, m3 = _split(p.link_masses_kg)
    i1, i2, i3 = _split(p.link_inertias_kgm2)
    (cos2, cos3, cos23), _ = relative_trig(pose)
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
    m11, m12, m13, m22, m23, m33 = _mass_entries(p, posture(theta))
    mass = jnp.stack([jnp.stack([m11, m12, m13]), jnp.stack([m12, m22, m23]), jnp.stack([m13, m23, m33])])
    # XLA may round the two copies of an off-diagonal entry differently; averaging makes M exactly symmetric.
    return 0.5 * (mass + mass.T)


def _solve_mass(entries, rhs):
    """M^-1 rhs (3 scalars) for the symmetric 3x3 M given by its entries, by the adjugate (no LU)."""
    a, b, c, d, e, f = entries
    cof_a, cof_b, cof_c = d * f - e * e, c * e - b * f, b * e - c * d
    cof_d, cof_e, cof_f = a * f - c * c, b * c - a * e, a * d - b * b
    inv_det = 1.0 / (a * cof_a + b * cof_b + c * cof_c)
    x, y, z = rhs
    return (inv_det * (cof_a * x + cof_b * y + cof_c * z),
            inv_det * (cof_b * x + cof_d * y + cof_e * z),
            inv_det * (cof_c * x + cof_e * y + cof_f * z))


def _coriolis(p, pose, omega):
    l1, l2 = p.link_lengths_m[0], p.link_lengths_m[1]
    c2, c3 = p.com_distances_m[1], p.com_distances_m[2]
    m2, m3 = p.link_masses_kg[1], p.link_masses_kg[2]
    _, (sin2, sin3, sin23) = relative_trig(pose)
    alpha = (m2 * c2 + m3 * l2) * l1 * sin2
    beta = m3 * c3 * l1 * sin23
    gamma = m3 * c3 * l2 * sin3
    w1, w2, w3 = omega
    wrist_terms = 2.0 * w1 * w3 + 2.0 * w2 * w3 + w3 * w3
    return (-(alpha + beta) * (2.0 * w1 * w2 + w2 * w2) - (beta + gamma) * wrist_terms,
            (alpha + beta) * w1 * w1 - gamma * wrist_terms,
            beta * w1 * w1 + gamma * (w1 + w2) ** 2)


def coriolis(p, theta, omega):
    """Coriolis and centrifugal torques h(theta, omega), (3,) in N m (E16): M theta'' + h = tau."""
    theta = as_array("theta", theta, (3,), p.dtype)
    omega = as_array("omega", omega, (3,), p.dtype)
    return jnp.stack(_coriolis(p, posture(theta), _split(omega)))


def _stop_push(stiffness, damping, transition, depth, inward_speed):
    """Outward torque magnitude (N m) of one soft stop at penetration `depth` >= 0 (rad), moving into it at
    `inward_speed` (rad/s): K spring(depth) + C ramp(depth) inward_speed, never negative (a stop pushes, it
    does not pull). spring is depth^2 / (2 w) up to the transition width w and depth - w / 2 beyond (C^1, slope
    capped at 1), ramp is min(depth / w, 1): both are exactly zero inside the range of motion and their slopes
    are capped, so the stop's stiffness and damping are bounded however deep the joint goes."""
    spring = jnp.where(depth < transition, 0.5 * depth * depth / transition, depth - 0.5 * transition)
    ramp = jnp.minimum(depth / transition, 1.0)
    return jnp.maximum(stiffness * spring + damping * ramp * inward_speed, 0.0)


def _joint_stops(p, k, angle, speed):
    """Joint k's soft stops at `angle` (rad) moving at `speed` (rad/s): (torque N m, its stiffness
    -d torque/d angle N m/rad, its damping -d torque/d speed N m s/rad).

    The slopes are those of the stop that pushes (zero where none does): K spring'(d) plus the damping term's
    C ramp'(d) v while the joint moves in, and C ramp(d)."""
    stiffness, damping, transition = (p.stop_stiffness_nm_per_rad[k], p.stop_damping_nms_per_rad[k],
                                      p.stop_transition_rad)
    pushes, depth_slopes, speed_slopes = [], [], []
    for depth, inward_speed in ((jnp.maximum(p.joint_lower_rad[k] - angle, 0.0), -speed),
                                (jnp.maximum(angle - p.joint_upper_rad[k], 0.0), speed)):
        push = _stop_push(stiffness, damping, transition, depth, inward_speed)
        onset = depth < transition
        active = push > 0.0
        pushes.append(push)
        depth_slopes.append(jnp.where(active, stiffness * jnp.where(onset, depth / transition, 1.0)
                                      + damping * jnp.where(onset, jnp.maximum(inward_speed, 0.0) / transition, 0.0),
                                      0.0))
        speed_slopes.append(jnp.where(active, damping * jnp.minimum(depth / transition, 1.0), 0.0))
    # at most one of the two stops is reached
    return pushes[0] - pushes[1], depth_slopes[0] + depth_slopes[1], speed_slopes[0] + speed_slopes[1]


def _damping_and_limits(p, theta, omega):
    return tuple(_joint_stops(p, k, theta[k], omega[k])[0] - p.joint_damping_nms_per_rad[k] * omega[k]
                 for k in range(3))


def joint_damping_and_limit_torques(p, theta, omega):
    """Non-muscle joint torques (3,), N m: viscous damping -B omega plus the soft stops.

    Past a stop by depth d (rad) a joint moving into it at speed v feels the outward torque
    max(0, K spring(d) + C ramp(d) v), with spring(d) = d^2 / (2 w) for d < w, d - w / 2 beyond, and
    ramp(d) = min(d / w, 1): per joint stiffness K (`p.stop_stiffness_nm_per_rad`), damping C
    (`p.stop_damping_nms_per_rad`), transition width w (`p.stop_transition_rad`). Exactly zero inside the
    range of motion.
    """
    theta = as_array("theta", theta, (3,), p.dtype)
    omega = as_array("omega", omega, (3,), p.dtype)
    return jnp.stack(_damping_and_limits(p, _split(theta), _split(omega)))


def _muscle_torques(p, pose, omega, activation):
    """The joint torques the muscles make, 3 scalars in N m."""
    spans = spanned_joints(p)
    paths = muscle_paths(p, pose)
    forces = hill_force(p.max_isometric_force_n, activation, *fibers(p, paths, omega))
    torques = [0.0, 0.0, 0.0]
    for i, path in enumerate(paths):
        for j in np.flatnonzero(spans[i]):  # tau_j = sum_i r_ij F_i with r = -dl/dtheta
            torques[j] = torques[j] - path.length_gradient[j] * forces[i]
    return tuple(torques)


def _joint_torques(p, state):
    muscle = _muscle_torques(p, state.theta, state.omega, state.activation)
    other = _damping_and_limits(p, state.theta.theta, state.omega)
    return tuple(m + o for m, o in zip(muscle, other))


def joint_torques(p, state):
    """Total joint torques (3,), N m: muscle torques r^T F plus damping and soft stops."""
    return jnp.stack(_joint_torques(p, _unpack(checked_state(p, state))))


def _joint_acceleration(p, pose, omega, torque):
    bias = _coriolis(p, pose, omega)
    return _solve_mass(_mass_entries(p, pose), tuple(t - h for t, h in zip(torque, bias)))


def joint_acceleration(p, theta, omega, torque):
    """Forward dynamics theta'' = M^-1 (torque - h), (3,) in rad/s^2, for joint torques (3,) in N m."""
    theta = as_array("theta", theta, (3,), p.dtype)
    omega = as_array("omega", omega, (3,), p.dtype)
    torque = as_array("torque", torque, (3,), p.dtype)
    return jnp.stack(_joint_acceleration(p, posture(theta), _split(omega), _split(torque)))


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
    return _activation_rate(p, activation, _checked_excitation(p, excitation))


def _derivative(p, state, excitation):
    """Time derivative of an unpacked state, as an ArmState of tuples (theta' = omega, omega', a')."""
    torque = _joint_torques(p, state)
    acceleration = _joint_acceleration(p, state.theta, state.omega, torque)
    return ArmState(state.omega, acceleration, _activation_rate(p, state.activation, excitation))


def state_derivative(p, state, excitation):
    """Time derivative of the state as an `ArmState` (omega rad/s, theta'' rad/s^2, da/dt 1/s).

    excitation (9,) is clipped to [0, 1].
    """
    rate = _derivative(p, _unpack(checked_state(p, state)), _checked_excitation(p, excitation))
    return ArmState(jnp.stack(rate.theta), jnp.stack(rate.omega), rate.activation)


def _moved(state, rate, dt):
    """state + dt * rate for an unpacked state and a rate from `_derivative`."""
    theta = tuple(q + dt * dq for q, dq in zip(state.theta.theta, rate.theta))
    omega = tuple(w + dt * dw for w, dw in zip(state.omega, rate.omega))
    return ArmState(posture(theta), omega, state.activation + dt * rate.activation)


def _semi_implicit_euler(p, state, excitation, dt):
    """omega' = omega + dt theta'', theta' = theta + dt omega', with the soft stops taken implicitly.

    The stops are stiff and zero inside the range, so an explicit step lets a fast joint (the whipped wrist
    at ~120 rad/s moves ~7 deg per ms) pass its limit by a whole step's travel before they act. Here they act
    at the end of the step: linearised about theta + dt omega, M (omega' - omega) = dt (tau_rest - h +
    tau_stop(theta', omega')) becomes (M + dt C + dt^2 K) theta'' = tau_rest - h + tau_stop(theta + dt omega,
    omega) (a linearly implicit Euler step in the stops: first order like the rest, stable for any stop
    stiffness). Inside the range it is the plain semi-implicit Euler step of `state_derivative`."""
    pose, omega = state.theta, state.omega
    muscle = _muscle_torques(p, pose, omega, state.activation)
    # the stops where the step would end at the current speed
    stop, stiffness, damping = zip(*(_joint_stops(p, k, pose.theta[k] + dt * omega[k], omega[k]) for k in range(3)))
    bias = _coriolis(p, pose, omega)
    rhs = tuple(m + s - p.joint_damping_nms_per_rad[k] * omega[k] - h
                for k, (m, s, h) in enumerate(zip(muscle, stop, bias)))
    m11, m12, m13, m22, m23, m33 = _mass_entries(p, pose)
    extra = [dt * (c + dt * k) for k, c in zip(stiffness, damping)]
    acceleration = _solve_mass((m11 + extra[0], m12, m13, m22 + extra[1], m23, m33 + extra[2]), rhs)
    omega = tuple(w + dt * dw for w, dw in zip(omega, acceleration))
    theta = tuple(q + dt * w for q, w in zip(pose.theta, omega))
    activation = state.activation + dt * _activation_rate(p, state.activation, excitation)
    return ArmState(posture(theta), omega, activation)


def _rk4(p, state, excitation, dt):
    # The four stages run as a loop over their coefficients, so the derivative is compiled once, not 4 times.
    def stage(carry, coefficients):
        previous_rate, total = carry
        offset, weight = coefficients
        rate = _derivative(p, _moved(state, previous_rate, offset * dt), excitation)
        return (rate, jax.tree.map(lambda s, k: s + weight * k, total, rate)), None

    zero = _derivative_zeros(state)
    coefficients = (jnp.asarray([0.0, 0.5, 0.5, 1.0], state.activation.dtype),
                    jnp.asarray([1.0, 2.0, 2.0, 1.0], state.activation.dtype) / 6.0)
    (_, rate), _ = jax.lax.scan(stage, (zero, zero), coefficients)
    return _moved(state, rate, dt)


def _derivative_zeros(state):
    zeros = tuple(jnp.zeros_like(q) for q in state.theta.theta)
    return ArmState(zeros, zeros, jnp.zeros_like(state.activation))


_INTEGRATE = {"semi_implicit_euler": _semi_implicit_euler, "rk4": _rk4}


def _step(p, state, excitation, dt):
    new = _INTEGRATE[p.integrator](p, state, excitation, dt)
    return new._replace(activation=jnp.clip(new.activation, 0.0, 1.0))


def step(p, state, excitation, dt=None):
    """One physics step of `dt` s (default `p.physics_dt_s`) with `p.integrator`; returns the new ArmState.

    excitation (9,) is clipped to [0, 1]; the new activation is clipped to [0, 1].
    """
    state = _unpack(checked_state(p, state))
    dt = p.physics_dt_s if dt is None else jnp.asarray(dt, p.dtype)
    return _pack(_step(p, state, _checked_excitation(p, excitation), dt))


# Reverse mode through a scan of physics steps recomputes each step from its start state instead of stacking
# the step's hundreds of scalar intermediates for every substep: a smaller program (a rollout's gradient
# compiles in about a quarter less time) and less memory. Without differentiation it is the plain step.
_checkpointed_step = jax.checkpoint(_step)


def _control_step(p, state, excitation):
    def substep(current, _):
        return _checkpointed_step(p, current, excitation, p.physics_dt_s), None

    return jax.lax.scan(substep, state, None, length=p.substeps)[0]


def control_step(p, state, excitation):
    """`p.substeps` physics steps (default 50 x 1 ms) with `excitation` (9,) held; returns the new ArmState."""
    state = _unpack(checked_state(p, state))
    return _pack(_control_step(p, state, _checked_excitation(p, excitation)))


def rollout(p, state, excitations):
    """Control steps for each row of `excitations` (T, 9); returns the ArmState after each, fields (T, ...)."""
    state = _unpack(checked_state(p, state))
    excitations = jnp.clip(as_matrix_rows("excitations", excitations, (9,), p.dtype), 0.0, 1.0)

    def one(current, excitation):
        new = _control_step(p, current, excitation)
        return new, _pack(new)

    return jax.lax.scan(one, state, excitations)[1]

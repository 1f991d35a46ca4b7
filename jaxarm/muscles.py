"""Muscle paths, moment arms and rigid-tendon Hill muscle forces (arm_model.md §2-3, E4-E11).

Paths are straight lines between attachment points fixed in body frames (`ArmParams.origin_points_m`,
`insertion_points_m`): forward kinematics, then a norm. Moment arms come from the same geometry in closed
form: rotating joint j moves every point distal to it by z x (point - joint_j), so

    dl_i/dtheta_j = [j moves the insertion only] cross(p_ins - p_j, u_i) - [j moves the origin only] cross(p_orig - p_j, u_i)

with u_i the unit vector from origin to insertion; r = -dl/dtheta (m), positive for flexors.

Curves: active force-length and force-velocity of De Groote, Kinney, Rao & Fregly, J. Biomech. Eng. 138(2)
(2016), constants as in OpenSim's DeGrooteFregly2016Muscle (the Gaussian denominator is squared); passive
force-length of Thelen, J. Biomech. Eng. 125(1) (2003), zero below the optimal fibre length.
Rigid tendon, no pennation: fibre length l_M = l_MT - l_TS, normalised l_norm = l_M / l_opt, fibre velocity
v_norm = (d l_MT / dt) / v_max with v_max = `max_contraction_velocity_lopt_per_s` * l_opt (negative =
shortening). Force: F = F_max (a f_L(l_norm) f_V(v_norm) + f_PE(l_norm)) in N.
"""

import dataclasses

import jax.numpy as jnp
import numpy as np

from jaxarm._checks import as_array
from jaxarm.kinematics import body_frames, cross2

# De Groote 2016 active force-length: three Gaussians (b1k, b2k, b3k, b4k), k = 1..3, dimensionless.
_FL_B1 = (0.815067, 0.433005, 0.1)
_FL_B2 = (1.055033, 0.716775, 1.0)
_FL_B3 = (0.162385, -0.029947, 0.353553)
_FL_B4 = (0.063303, 0.200357, 0.0)
# The second Gaussian's width b32 + b42 l vanishes at l = 0.149; the curve is evaluated at l >= this.
_FL_MIN_LENGTH = 0.2
# De Groote 2016 force-velocity: f_V = d1 asinh(d2 v + d3) + d4, dimensionless.
_FV_D = (-0.32113, -8.149, -0.374, 0.88253)
# Thelen 2003 passive curve: shape factor k_PE and the strain at which it reaches F_max.
_PE_SHAPE = 4.0
_PE_STRAIN_AT_FMAX = 0.6
_PE_NORMALISER = float(np.expm1(_PE_SHAPE))  # a Python float keeps the caller's dtype


def force_length(l_norm):
    """Active force-length curve f_L (dimensionless), De Groote 2016; f_L(1) = 1.

    Evaluated at max(l_norm, 0.2): below that the curve is ~0 and its second Gaussian degenerates.
    """
    l_norm = jnp.maximum(jnp.asarray(l_norm), _FL_MIN_LENGTH)
    total = 0.0
    for b1, b2, b3, b4 in zip(_FL_B1, _FL_B2, _FL_B3, _FL_B4):
        width = b3 + b4 * l_norm
        total = total + b1 * jnp.exp(-0.5 * jnp.square((l_norm - b2) / width))
    return total


def force_velocity(v_norm):
    """Force-velocity curve f_V (dimensionless), De Groote 2016: f_V(0) = 1, f_V(-1) = 0, f_V(1) = 1.794.

    v_norm < 0 is shortening. Below -1 (shortening faster than v_max) the curve would turn negative and make
    the muscle push; it is held at 0 there.
    """
    d1, d2, d3, d4 = _FV_D
    return jnp.maximum(d1 * jnp.arcsinh(d2 * jnp.asarray(v_norm) + d3) + d4, 0.0)


def passive_force(l_norm):
    """Passive fibre force f_PE (dimensionless), Thelen 2003: 0 for l_norm <= 1, 1 at l_norm = 1.6."""
    stretch = jnp.maximum(jnp.asarray(l_norm) - 1.0, 0.0)
    return jnp.expm1(_PE_SHAPE * stretch / _PE_STRAIN_AT_FMAX) / _PE_NORMALISER


def _points_in_base(local_points, bodies, origins, cos, sin):
    """Attachment points (9, 2) from body-frame coordinates; `bodies` is static, so indexing is free."""
    index = np.asarray(bodies)
    c, s, o = cos[index], sin[index], origins[index]
    x = o[:, 0] + c * local_points[:, 0] - s * local_points[:, 1]
    y = o[:, 1] + s * local_points[:, 0] + c * local_points[:, 1]
    return jnp.stack([x, y], axis=-1)


def _moved_alone(moving, other):
    """Static (9, 3) mask: joint j moves the `moving` attachment but not the `other` one (the muscle spans j).

    A joint that moves both ends (or neither) leaves the length unchanged, so its moment arm is exactly 0.
    """
    distal = np.arange(1, 4)[None, :]
    return ((np.asarray(moving)[:, None] >= distal) & (np.asarray(other)[:, None] < distal)).astype(np.float64)


def path_geometry(p, theta):
    """Attachment points, lengths and length Jacobian in one pass (theta already checked).

    Returns (origins (9, 2) m, insertions (9, 2) m, l_MT (9,) m, dl/dtheta (9, 3) m/rad).
    """
    frames, cos, sin = body_frames(p, theta)
    origins = _points_in_base(p.origin_points_m, p.origin_bodies, frames, cos, sin)
    insertions = _points_in_base(p.insertion_points_m, p.insertion_bodies, frames, cos, sin)
    delta = insertions - origins
    lengths = jnp.sqrt(jnp.sum(jnp.square(delta), axis=-1))
    unit = delta / lengths[:, None]
    joints = frames[1:]  # shoulder, elbow, wrist: the proximal joints of bodies 1..3
    moved_insertion = cross2(insertions[:, None, :] - joints[None], unit[:, None, :])
    moved_origin = cross2(origins[:, None, :] - joints[None], unit[:, None, :])
    dtype = lengths.dtype
    dl_dtheta = (jnp.asarray(_moved_alone(p.insertion_bodies, p.origin_bodies), dtype) * moved_insertion
                 - jnp.asarray(_moved_alone(p.origin_bodies, p.insertion_bodies), dtype) * moved_origin)
    return origins, insertions, lengths, dl_dtheta


def muscle_attachment_points(p, theta):
    """(origins (9, 2), insertions (9, 2)) of the muscle paths in the base frame, m."""
    theta = as_array("theta", theta, (3,), p.dtype)
    origins, insertions, _, _ = path_geometry(p, theta)
    return origins, insertions


def muscle_lengths(p, theta):
    """Musculotendon lengths l_MT (9,), m: distance from origin to insertion."""
    theta = as_array("theta", theta, (3,), p.dtype)
    return path_geometry(p, theta)[2]


def moment_arms(p, theta):
    """Moment arms r = -d l_MT / d theta, (9, 3) in m (per rad); > 0 means the muscle flexes that joint."""
    theta = as_array("theta", theta, (3,), p.dtype)
    return -path_geometry(p, theta)[3]


def normalise_fibers(p, lengths, dl_dtheta, omega):
    """(l_norm, v_norm) from path lengths and their Jacobian (inputs already checked)."""
    l_opt = p.optimal_fiber_length_m
    l_norm = (lengths - p.tendon_slack_length_m) / l_opt
    v_norm = jnp.sum(dl_dtheta * omega, axis=-1) / (p.max_contraction_velocity_lopt_per_s * l_opt)
    return l_norm, v_norm


def fiber_state(p, theta, omega):
    """Normalised fibre length l_M / l_opt and velocity v_M / v_max, each (9,) and dimensionless.

    theta (3,) rad, omega (3,) rad/s. v_norm < 0 is shortening.
    """
    theta = as_array("theta", theta, (3,), p.dtype)
    omega = as_array("omega", omega, (3,), p.dtype)
    _, _, lengths, dl_dtheta = path_geometry(p, theta)
    return normalise_fibers(p, lengths, dl_dtheta, omega)


def active_force_gain(p, theta, omega):
    """F_max f_L f_V (9,), N per unit activation: the muscle force is activation * this + passive force."""
    l_norm, v_norm = fiber_state(p, theta, omega)
    return p.max_isometric_force_n * force_length(l_norm) * force_velocity(v_norm)


def passive_muscle_force(p, theta):
    """F_max f_PE (9,), N: the force a muscle exerts at zero activation (it does not depend on velocity)."""
    l_norm, _ = fiber_state(p, theta, jnp.zeros(3, p.dtype))
    return p.max_isometric_force_n * passive_force(l_norm)


def hill_forces(p, l_norm, v_norm, activation):
    """F_max (a f_L f_V + f_PE), N, from normalised fibre state and activation (inputs already checked)."""
    active = force_length(l_norm) * force_velocity(v_norm)
    return p.max_isometric_force_n * (activation * active + passive_force(l_norm))


def muscle_forces(p, state):
    """Muscle (= tendon) forces (9,) in N at an `ArmState`; >= 0 (muscles only pull)."""
    l_norm, v_norm = fiber_state(p, state.theta, state.omega)
    activation = as_array("activation", state.activation, (9,), p.dtype)
    return hill_forces(p, l_norm, v_norm, activation)


def with_operating_point(p, reference_fiber_length):
    """`p` with tendon offsets that put every fibre at `reference_fiber_length` * l_opt at the reference posture."""
    reference_lengths = muscle_lengths(p, p.reference_posture_rad)
    slack = reference_lengths - reference_fiber_length * p.optimal_fiber_length_m
    return dataclasses.replace(p, tendon_slack_length_m=slack)

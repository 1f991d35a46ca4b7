"""Muscle paths, moment arms and rigid-tendon Hill muscle forces (docs/arm_model.md §2-3, E4-E11).

Paths are straight lines between attachment points fixed in body frames (`ArmParams.origin_points_m`,
`insertion_points_m`): forward kinematics, then a norm. Moment arms come from the same geometry in closed
form: rotating joint j moves every point distal to it by z x (point - joint_j), so

    dl_i/dtheta_j = [j moves the insertion only] cross(p_ins - p_j, u_i)
                  - [j moves the origin only] cross(p_orig - p_j, u_i)

with u_i the unit vector from origin to insertion; r = -dl/dtheta (m), positive for flexors.

Curves: active force-length and force-velocity of De Groote, Kinney, Rao & Fregly, J. Biomech. Eng. 138(2)
(2016), constants as in OpenSim's DeGrooteFregly2016Muscle (the Gaussian denominator is squared); passive
force-length of Thelen, J. Biomech. Eng. 125(1) (2003), zero below the optimal fibre length.
Rigid tendon, no pennation: fibre length l_M = l_MT - l_TS, normalised l_norm = l_M / l_opt, fibre velocity
v_norm = (d l_MT / dt) / v_max with v_max = `max_contraction_velocity_lopt_per_s` * l_opt (negative =
shortening). Force: F = F_max (a f_L(l_norm) f_V(v_norm) + f_PE(l_norm)) in N.
"""

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxarm._checks import as_array
from jaxarm.kinematics import body_frames, posture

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
    x = d2 * jnp.asarray(v_norm) + d3
    # asinh(x) = log(|x| + sqrt(x^2 + 1)) with the sign of x: exact, no cancellation, one log and one sqrt
    # (cheaper than jnp.arcsinh's branches); `where` instead of abs keeps the derivative right at x = 0.
    magnitude = jnp.where(x >= 0.0, x, -x)
    asinh = jnp.log(magnitude + jnp.sqrt(magnitude * magnitude + 1.0))
    return jnp.maximum(d1 * jnp.where(x >= 0.0, asinh, -asinh) + d4, 0.0)


def passive_force(l_norm):
    """Passive fibre force f_PE (dimensionless), Thelen 2003: 0 for l_norm <= 1, 1 at l_norm = 1.6."""
    stretch = jnp.maximum(jnp.asarray(l_norm) - 1.0, 0.0)
    return jnp.expm1(_PE_SHAPE * stretch / _PE_STRAIN_AT_FMAX) / _PE_NORMALISER


def _to_base(frames, body, local_point):
    """Base-frame (x, y) of a point with body-frame coordinates `local_point` (2,); `body` is static."""
    if body == 0:  # the trunk frame is the base frame
        return local_point[0], local_point[1]
    origin_x, origin_y, cos, sin = (component[body] for component in frames)
    return (origin_x + cos * local_point[0] - sin * local_point[1],
            origin_y + sin * local_point[0] + cos * local_point[1])


def spanned_joints(p):
    """Static (9, 3) bool NumPy mask: muscle i spans joint j, i.e. joint j moves one attachment only."""
    distal = np.arange(1, 4)[None, :]  # body k + 1 is the first body moved by joint k
    moves_origin = np.asarray(p.origin_bodies)[:, None] >= distal
    moves_insertion = np.asarray(p.insertion_bodies)[:, None] >= distal
    return moves_origin != moves_insertion


class MusclePath(NamedTuple):
    """One muscle's path as scalars (m): the hot path of every step works on these, so that batched code
    stays elementwise over the batch (XLA:CPU is slow at reductions over tiny axes).

    length_gradient holds dl/dtheta_j (m/rad) for j = 0, 1, 2; the entry of a joint the muscle does not span is
    the Python float 0.0 (exactly zero, and no computation).
    """

    origin_x: jax.Array
    origin_y: jax.Array
    insertion_x: jax.Array
    insertion_y: jax.Array
    length: jax.Array
    length_gradient: tuple


def muscle_paths(p, pose):
    """The 9 `MusclePath`s at a `Posture`."""
    frames = body_frames(p, pose)
    paths = []
    for i, (origin_body, insertion_body) in enumerate(zip(p.origin_bodies, p.insertion_bodies)):
        origin_x, origin_y = _to_base(frames, origin_body, p.origin_points_m[i])
        insertion_x, insertion_y = _to_base(frames, insertion_body, p.insertion_points_m[i])
        delta_x, delta_y = insertion_x - origin_x, insertion_y - origin_y
        length = jnp.sqrt(delta_x * delta_x + delta_y * delta_y)
        unit_x, unit_y = delta_x / length, delta_y / length
        gradient = []
        for joint in range(3):
            # Joint k sits at the origin of body k + 1 and moves bodies k + 1 and beyond.
            joint_x, joint_y = frames[0][joint + 1], frames[1][joint + 1]
            moves_origin, moves_insertion = origin_body > joint, insertion_body > joint
            if moves_insertion and not moves_origin:
                gradient.append((insertion_x - joint_x) * unit_y - (insertion_y - joint_y) * unit_x)
            elif moves_origin and not moves_insertion:
                gradient.append((joint_x - origin_x) * unit_y - (joint_y - origin_y) * unit_x)
            else:
                gradient.append(0.0)
        paths.append(MusclePath(origin_x, origin_y, insertion_x, insertion_y, length, tuple(gradient)))
    return paths


def path_geometry(p, theta):
    """(origins (9, 2) m, insertions (9, 2) m, l_MT (9,) m, dl/dtheta (9, 3) m/rad); theta already checked."""
    paths = muscle_paths(p, posture(theta))
    origins = jnp.stack([jnp.stack([path.origin_x, path.origin_y]) for path in paths])
    insertions = jnp.stack([jnp.stack([path.insertion_x, path.insertion_y]) for path in paths])
    lengths = jnp.stack([path.length for path in paths])
    gradient = jnp.stack([jnp.stack(path.length_gradient) for path in paths])
    return origins, insertions, lengths, jnp.asarray(gradient, lengths.dtype)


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


def fibers(p, paths, omega):
    """(l_norm (9,), v_norm (9,)) of the muscles on `paths`, at joint velocities omega (3 values, rad/s)."""
    spans = spanned_joints(p)
    lengths = jnp.stack([path.length for path in paths])
    length_rates = jnp.stack([sum(path.length_gradient[j] * omega[j] for j in np.flatnonzero(spans[i]))
                              for i, path in enumerate(paths)])
    l_opt = p.optimal_fiber_length_m
    return ((lengths - p.tendon_slack_length_m) / l_opt,
            length_rates / (p.max_contraction_velocity_lopt_per_s * l_opt))


def fiber_state(p, theta, omega):
    """Normalised fibre length l_M / l_opt and velocity v_M / v_max, each (9,) and dimensionless.

    theta (3,) rad, omega (3,) rad/s. v_norm < 0 is shortening.
    """
    theta = as_array("theta", theta, (3,), p.dtype)
    omega = as_array("omega", omega, (3,), p.dtype)
    return fibers(p, muscle_paths(p, posture(theta)), omega)


def hill_force(max_force, activation, l_norm, v_norm):
    """F_max (a f_L(l_norm) f_V(v_norm) + f_PE(l_norm)), N; elementwise, for one muscle or all."""
    return max_force * (activation * force_length(l_norm) * force_velocity(v_norm) + passive_force(l_norm))


def active_force_gain(p, theta, omega):
    """F_max f_L f_V (9,), N per unit activation: the muscle force is activation * this + passive force."""
    l_norm, v_norm = fiber_state(p, theta, omega)
    return p.max_isometric_force_n * force_length(l_norm) * force_velocity(v_norm)


def passive_muscle_force(p, theta):
    """F_max f_PE (9,), N: the force a muscle exerts at zero activation (it does not depend on velocity)."""
    l_norm, _ = fiber_state(p, theta, jnp.zeros(3, p.dtype))
    return p.max_isometric_force_n * passive_force(l_norm)


def muscle_forces(p, state):
    """Muscle (= tendon) forces (9,) in N at an `ArmState`; >= 0 (muscles only pull)."""
    l_norm, v_norm = fiber_state(p, state.theta, state.omega)
    activation = as_array("activation", state.activation, (9,), p.dtype)
    return hill_force(p.max_isometric_force_n, activation, l_norm, v_norm)


def with_operating_point(p, reference_fiber_length):
    """`p` with the tendon offsets that put every fibre at `reference_fiber_length` * l_opt at the reference
    posture (only the offsets change; `default_params` also rescales F_max)."""
    reference_lengths = muscle_lengths(p, p.reference_posture_rad)
    slack = reference_lengths - reference_fiber_length * p.optimal_fiber_length_m
    return dataclasses.replace(p, tendon_slack_length_m=slack)

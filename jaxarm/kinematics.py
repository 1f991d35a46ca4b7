"""Planar forward kinematics of the 3-link arm (docs/arm_model.md §2, E1).

theta = (shoulder, elbow, wrist) in rad: theta_1 is the upper arm's angle from the base x axis, theta_2 and
theta_3 are relative angles (0 = straight, + = flexion). Link k points along e(phi_k) = (cos phi_k, sin phi_k)
with phi = cumulative sum of theta. Positions are in m, in the base frame at the shoulder.
"""

from typing import NamedTuple

import jax.numpy as jnp

from jaxarm._checks import as_array


class Posture(NamedTuple):
    """Joint angles with the cosines and sines of the link angles phi, each a 3-tuple of scalars.

    The integrators carry a Posture from step to step: the trigonometric functions of a posture are then
    computed once, where the posture is updated. XLA:CPU otherwise recomputes them inside every fused loop
    that uses them, which made them the largest cost of a step.
    """

    theta: tuple
    cos: tuple
    sin: tuple


def posture(theta):
    """The `Posture` of joint angles theta (3 scalars or a (3,) array, rad)."""
    phi1 = theta[0]
    phi2 = phi1 + theta[1]
    phi3 = phi2 + theta[2]
    return Posture((theta[0], theta[1], theta[2]), (jnp.cos(phi1), jnp.cos(phi2), jnp.cos(phi3)),
                   (jnp.sin(phi1), jnp.sin(phi2), jnp.sin(phi3)))


def relative_trig(pose):
    """cos and sin of (theta_2, theta_3, theta_2 + theta_3) from the link angles, by angle differences."""
    (c1, c2, c3), (s1, s2, s3) = pose.cos, pose.sin
    return (c2 * c1 + s2 * s1, c3 * c2 + s3 * s2, c3 * c1 + s3 * s1), \
        (s2 * c1 - c2 * s1, s3 * c2 - c3 * s2, s3 * c1 - c3 * s1)


def body_frames(p, pose):
    """Frames of the 4 bodies (trunk, upper arm, forearm, hand) as 4-tuples of scalars:
    (origin_x, origin_y, cos, sin), origins in m.

    A body's origin is its proximal joint (the trunk's is the shoulder) and its x axis runs along the link.
    Scalars rather than stacked arrays, so that batched code stays elementwise over the batch.
    """
    (cos1, cos2, cos3), (sin1, sin2, sin3) = pose.cos, pose.sin
    elbow_x, elbow_y = p.link_lengths_m[0] * cos1, p.link_lengths_m[0] * sin1
    wrist_x, wrist_y = elbow_x + p.link_lengths_m[1] * cos2, elbow_y + p.link_lengths_m[1] * sin2
    # The trunk's frame and the shoulder are constant: Python floats, so no work is spent on them.
    return (0.0, 0.0, elbow_x, wrist_x), (0.0, 0.0, elbow_y, wrist_y), (1.0, cos1, cos2, cos3), \
        (0.0, sin1, sin2, sin3)


def joint_positions(p, theta):
    """Shoulder, elbow, wrist and hand (endpoint) positions, (4, 2) in m."""
    theta = as_array("theta", theta, (3,), p.dtype)
    origin_x, origin_y, cos, sin = body_frames(p, posture(theta))
    hand_x = origin_x[3] + p.link_lengths_m[2] * cos[3]
    hand_y = origin_y[3] + p.link_lengths_m[2] * sin[3]
    positions = jnp.stack([jnp.stack(origin_x[1:] + (hand_x,)), jnp.stack(origin_y[1:] + (hand_y,))], axis=-1)
    return positions.astype(p.dtype)


def endpoint(p, theta):
    """Hand (endpoint) position (2,) in m."""
    return joint_positions(p, theta)[3]


def endpoint_jacobian(p, theta):
    """d endpoint / d theta, (2, 3) in m/rad.

    Rotating joint j moves the hand perpendicular to the line from joint j to the hand: column j is
    z x (hand - joint_j), in closed form instead of autodiff.
    """
    positions = joint_positions(p, theta)
    lever = positions[3] - positions[:3]
    return jnp.stack([-lever[:, 1], lever[:, 0]])

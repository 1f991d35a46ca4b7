"""Planar forward kinematics of the 3-link arm (arm_model.md §2, E1).

theta = (shoulder, elbow, wrist) in rad: theta_1 is the upper arm's angle from the base x axis, theta_2 and
theta_3 are relative angles (0 = straight, + = flexion). Link k points along e(phi_k) = (cos phi_k, sin phi_k)
with phi = cumulative sum of theta. Positions are in m, in the base frame at the shoulder.
"""

import jax.numpy as jnp

from jaxarm._checks import as_array


def cross2(a, b):
    """z component of the 2-D cross product a x b over the last axis."""
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def body_frames(p, theta):
    """Frames of the 4 bodies (trunk, upper arm, forearm, hand): (origins (4, 2) m, cos (4,), sin (4,)).

    A body's origin is its proximal joint (the trunk's is the shoulder) and its x axis runs along the link.
    """
    phi1 = theta[0]
    phi2 = phi1 + theta[1]
    phi3 = phi2 + theta[2]
    phi = jnp.stack([phi1, phi2, phi3])
    cos, sin = jnp.cos(phi), jnp.sin(phi)
    segments = p.link_lengths_m[:2, None] * jnp.stack([cos[:2], sin[:2]], axis=-1)
    elbow = segments[0]
    wrist = elbow + segments[1]
    zero = jnp.zeros_like(elbow)
    origins = jnp.stack([zero, zero, elbow, wrist])
    one = jnp.ones_like(phi1)
    return origins, jnp.concatenate([one[None], cos]), jnp.concatenate([jnp.zeros_like(one)[None], sin])


def _hand(p, origins, cos, sin):
    return origins[3] + p.link_lengths_m[2] * jnp.stack([cos[3], sin[3]])


def joint_positions(p, theta):
    """Shoulder, elbow, wrist and hand (endpoint) positions, (4, 2) in m."""
    theta = as_array("theta", theta, (3,), p.dtype)
    origins, cos, sin = body_frames(p, theta)
    return jnp.concatenate([origins[1:], _hand(p, origins, cos, sin)[None]])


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

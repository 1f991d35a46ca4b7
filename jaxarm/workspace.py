"""Reachable hand positions: random samples, evenly spread target sets, and the distance of any point from
the reachable set.

Postures are drawn uniformly from the middle `range_fraction` of each joint's range of motion (the reach
study in docs/reach_design.md §1 uses the middle 70 %); the hand positions are their forward kinematics. Evenly
spread targets (the paper's 31 Position-Angle targets, its 10 test targets) come from farthest-point sampling
on a dense, seeded sample of that set, so they are deterministic for a given seed.
"""

import jax
import jax.numpy as jnp

from jaxarm.kinematics import endpoint, endpoint_jacobian


def _check_fraction(range_fraction):
    if not 0.0 < range_fraction <= 1.0:
        raise ValueError(f"range_fraction must be in (0, 1], got {range_fraction}")


def posture_bounds(p, range_fraction=0.7):
    """(lower (3,), upper (3,)) in rad: the middle `range_fraction` of each joint's range of motion."""
    _check_fraction(range_fraction)
    middle = 0.5 * (p.joint_lower_rad + p.joint_upper_rad)
    half = 0.5 * range_fraction * (p.joint_upper_rad - p.joint_lower_rad)
    return middle - half, middle + half


def sample_workspace(p, key, n, range_fraction=0.7):
    """n random reachable hand positions: (hands (n, 2) m, postures (n, 3) rad) with hands = endpoint(postures).

    Joint angles are uniform in the middle `range_fraction` of each joint's range (`posture_bounds`).
    """
    lower, upper = posture_bounds(p, range_fraction)
    postures = jax.random.uniform(key, (n, 3), p.dtype, lower, upper)
    return jax.vmap(lambda theta: endpoint(p, theta))(postures), postures


def spread_targets(p, n, range_fraction=0.7, seed=0, candidates=4096):
    """n hand positions spread evenly over the reach space: (hands (n, 2) m, postures (n, 3) rad).

    Farthest-point sampling over `candidates` hands from `sample_workspace` (seeded by `seed`): start at the
    candidate nearest the sample's centroid, then repeatedly add the candidate farthest from all chosen ones.
    """
    if not 1 <= n <= candidates:
        raise ValueError(f"n must be in [1, candidates={candidates}], got {n}")
    hands, postures = sample_workspace(p, jax.random.PRNGKey(seed), candidates, range_fraction)
    first = jnp.argmin(jnp.sum(jnp.square(hands - jnp.mean(hands, axis=0)), axis=-1))

    def add(distances, _):
        chosen = jnp.argmax(distances)
        return jnp.minimum(distances, jnp.sum(jnp.square(hands - hands[chosen]), axis=-1)), chosen

    initial = jnp.sum(jnp.square(hands - hands[first]), axis=-1)
    _, rest = jax.lax.scan(add, initial, None, length=n - 1)
    chosen = jnp.concatenate([first[None], rest])
    return hands[chosen], postures[chosen]



def _polish(p, target, theta, iterations, damping_m):
    """Projected damped least squares from `theta` towards `target`: a joint at a limit that the step would
    push further out is left out of the step (active set), the step is then clipped into the limits."""
    lower, upper = p.joint_lower_rad, p.joint_upper_rad
    eye = jnp.eye(2, dtype=p.dtype)

    def dls_step(jacobian, error):
        return jacobian.T @ jnp.linalg.solve(jacobian @ jacobian.T + damping_m ** 2 * eye, error)

    def iterate(_, theta):
        error = target - endpoint(p, theta)
        jacobian = endpoint_jacobian(p, theta)
        step = dls_step(jacobian, error)
        blocked = ((theta <= lower) & (step < 0)) | ((theta >= upper) & (step > 0))
        return jnp.clip(theta + dls_step(jnp.where(blocked[None, :], 0.0, jacobian), error), lower, upper)

    return jax.lax.fori_loop(0, iterations, iterate, theta)


def distance_to_workspace(p, targets, grid=128, iterations=20, damping_m=0.01):
    """(distance (n,) m, posture (n, 3) rad): for each target (n, 2) m, the smallest hand-target distance over
    the postures inside the joint limits, and a posture inside the limits that has it (the distance is
    attained, so never an underestimate). A point of the reachable set has distance 0 up to rounding.

    The shoulder angle is solved exactly: the elbow and wrist angles put the hand at a radius r and an angle
    alpha from the upper arm, and theta_1 sweeps that point over an arc of radius r, so the nearest point of
    the arc is the target's direction if it lies in the arc, else an end of the arc. The elbow and wrist
    angles are searched on a `grid` x `grid` grid over their ranges (moving them by half a cell moves the
    hand by at most (L2 + L3) dtheta_2 / 2 + L3 dtheta_3 / 2, about 5 mm at grid 128), then the best grid
    posture is refined by `iterations` steps of projected damped least squares (`damping_m`).
    """
    lower, upper = p.joint_lower_rad, p.joint_upper_rad
    targets = jnp.asarray(targets, p.dtype).reshape(-1, 2)
    theta2, theta3 = jnp.meshgrid(jnp.linspace(lower[1], upper[1], grid, dtype=p.dtype),
                                  jnp.linspace(lower[2], upper[2], grid, dtype=p.dtype), indexing="ij")
    theta2, theta3 = theta2.ravel(), theta3.ravel()
    lengths = p.link_lengths_m
    # the hand at theta_1 = 0 (in the upper arm's frame): radius and angle
    x = lengths[0] + lengths[1] * jnp.cos(theta2) + lengths[2] * jnp.cos(theta2 + theta3)
    y = lengths[1] * jnp.sin(theta2) + lengths[2] * jnp.sin(theta2 + theta3)
    radius, alpha = jnp.hypot(x, y), jnp.arctan2(y, x)
    width = upper[0] - lower[0]

    def nearest(target):
        rho, phi = jnp.linalg.norm(target), jnp.arctan2(target[1], target[0])
        into_arc = jnp.mod(phi - alpha - lower[0], 2 * jnp.pi)  # theta_1 - lower_1 that points the hand at the target
        inside = into_arc <= width
        at_end = lambda theta1: jnp.hypot(target[0] - radius * jnp.cos(theta1 + alpha),
                                          target[1] - radius * jnp.sin(theta1 + alpha))
        to_lower, to_upper = at_end(lower[0]), at_end(upper[0])
        distance = jnp.where(inside, jnp.abs(rho - radius), jnp.minimum(to_lower, to_upper))
        theta1 = jnp.where(inside, lower[0] + into_arc, jnp.where(to_lower <= to_upper, lower[0], upper[0]))
        best = jnp.argmin(distance)
        coarse = jnp.stack([theta1[best], theta2[best], theta3[best]])
        fine = _polish(p, target, coarse, iterations, damping_m)
        candidates = jnp.stack([coarse, fine])
        distances = jnp.linalg.norm(jax.vmap(lambda theta: endpoint(p, theta))(candidates) - target, axis=-1)
        return distances[jnp.argmin(distances)], candidates[jnp.argmin(distances)]

    return jax.lax.map(nearest, targets)

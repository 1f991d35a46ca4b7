"""Reachable hand positions: random samples and evenly spread target sets.

Postures are drawn uniformly from the middle `range_fraction` of each joint's range of motion (the reach
study in docs/reach_design.md §1 uses the middle 70 %); the hand positions are their forward kinematics. Evenly
spread targets (the paper's 31 Position-Angle targets, its 10 test targets) come from farthest-point sampling
on a dense, seeded sample of that set, so they are deterministic for a given seed.
"""

import jax
import jax.numpy as jnp

from jaxarm.kinematics import endpoint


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

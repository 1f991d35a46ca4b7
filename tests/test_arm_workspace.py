"""jaxarm.workspace: reachable samples and evenly spread target sets."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxarm as ja


def pairwise_min_distance(points):
    gaps = np.linalg.norm(points[:, None] - points[None], axis=-1)
    return gaps[~np.eye(len(points), dtype=bool)].min()


def covering_radius(targets, cloud):
    return np.linalg.norm(cloud[:, None] - targets[None], axis=-1).min(axis=1).max()


def test_samples_are_reachable_hands_of_postures_inside_the_bounds():
    p = ja.default_params()
    hands, postures = ja.sample_workspace(p, jax.random.PRNGKey(0), 500, range_fraction=0.7)
    lower, upper = (np.asarray(b) for b in ja.posture_bounds(p, 0.7))
    assert hands.shape == (500, 2) and postures.shape == (500, 3) and hands.dtype == jnp.float32
    assert np.all(np.asarray(postures) >= lower) and np.all(np.asarray(postures) <= upper)
    np.testing.assert_allclose(hands, jax.vmap(lambda t: ja.endpoint(p, t))(postures), atol=1e-6)
    limits = (np.asarray(p.joint_lower_rad), np.asarray(p.joint_upper_rad))
    np.testing.assert_allclose(upper - lower, 0.7 * (limits[1] - limits[0]), rtol=1e-6)
    again, _ = ja.sample_workspace(p, jax.random.PRNGKey(0), 500, range_fraction=0.7)
    other, _ = ja.sample_workspace(p, jax.random.PRNGKey(1), 500, range_fraction=0.7)
    np.testing.assert_array_equal(hands, again)
    assert not np.allclose(hands, other)


@pytest.mark.parametrize("count", [10, 31])
def test_spread_targets_are_deterministic_and_better_spread_than_random_picks(count):
    p = ja.default_params()
    hands, postures = ja.spread_targets(p, count)
    assert hands.shape == (count, 2) and postures.shape == (count, 3)
    np.testing.assert_array_equal(hands, ja.spread_targets(p, count)[0])
    np.testing.assert_allclose(hands, jax.vmap(lambda t: ja.endpoint(p, t))(postures), atol=1e-6)
    cloud = np.asarray(ja.sample_workspace(p, jax.random.PRNGKey(0), 4096)[0])  # the candidates themselves
    rng = np.random.default_rng(0)
    random_picks = [cloud[rng.choice(len(cloud), count, replace=False)] for _ in range(20)]
    spread = np.asarray(hands)
    assert pairwise_min_distance(spread) > max(pairwise_min_distance(r) for r in random_picks)
    assert covering_radius(spread, cloud) < min(covering_radius(r, cloud) for r in random_picks)


def test_bad_arguments_raise():
    p = ja.default_params()
    with pytest.raises(ValueError, match="range_fraction must be in"):
        ja.sample_workspace(p, jax.random.PRNGKey(0), 10, range_fraction=1.5)
    with pytest.raises(ValueError, match="n must be in"):
        ja.spread_targets(p, 5000)

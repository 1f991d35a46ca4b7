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


def test_distance_to_workspace_matches_a_brute_force_posture_grid():
    p = ja.default_params()
    lower, upper = (np.asarray(b, np.float64) for b in ja.joint_limits(p))
    rng = np.random.default_rng(3)
    on, _ = ja.sample_workspace(p, jax.random.PRNGKey(4), 20, 1.0)  # hands of postures inside the limits
    around = rng.uniform([-0.8, -0.5], [0.8, 0.8], (40, 2))  # in and out, near and far from the boundary
    targets = np.concatenate([np.asarray(on, np.float64), around, [[5.0, 5.0], [-3.0, 0.0], [0.0, 0.0]]])
    distance, posture = (np.asarray(a, np.float64) for a in ja.distance_to_workspace(p, targets))
    # the reference: float64 forward kinematics of a 90^3 grid of postures over the joint ranges (an upper
    # bound on the true distance, within a few mm of it)
    angles = np.meshgrid(*(np.linspace(lower[k], upper[k], 90) for k in range(3)), indexing="ij")
    phi = np.cumsum(np.stack([a.ravel() for a in angles]), axis=0)
    lengths = np.asarray(p.link_lengths_m, np.float64)[:, None]
    hands = np.stack([(lengths * np.cos(phi)).sum(0), (lengths * np.sin(phi)).sum(0)], axis=1)
    reference = np.array([np.linalg.norm(hands - t, axis=1).min() for t in targets])
    # never worse than the grid, up to 1e-5 m: float32 kinematics (about 1e-7 m) and the refinement's fixed 20
    # steps (a few um short of a minimum on a joint limit), both far below the 1 mm of `experiments.reach_metrics`
    assert np.all(distance <= reference + 1e-5)
    assert np.all((posture >= lower - 1e-6) & (posture <= upper + 1e-6))  # inside the limits (float32 rounding)
    attained = np.linalg.norm(np.asarray(jax.vmap(lambda t: ja.endpoint(p, t))(jnp.asarray(posture, p.dtype)))
                              - targets, axis=1)
    np.testing.assert_allclose(attained, distance, atol=1e-6)  # the posture returned has that distance
    assert np.all(distance[:20] < 1e-5)  # points of the workspace: distance 0 up to float32 rounding
    # the farthest the hand gets: elbow and wrist at their lower limits (5 deg each, the straightest), pointed at
    # (5, 5) m (45 deg, inside the shoulder's 10-150 deg)
    bend = np.array([0.0, lower[1], lower[1] + lower[2]])
    farthest = np.hypot(*(lengths[:, 0] * [np.cos(bend), np.sin(bend)]).sum(axis=1))
    assert distance[-3] == pytest.approx(np.hypot(5.0, 5.0) - farthest, abs=1e-5)
    assert distance[-2] > 3.0 - farthest  # behind the shoulder's range: farther than the farthest reach
    assert distance[-1] > 0.0  # the shoulder itself: the elbow's 150 deg keep the hand off it

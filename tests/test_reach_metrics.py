"""Reach metrics (experiments.reach_metrics) on hand-made trajectories, and the held-out target set."""

import json

import numpy as np
import pytest

import jaxarm
from experiments import reach_metrics
from experiments.control import Trajectory

P = jaxarm.default_params()


def trajectory(errors, speeds=None):
    errors = np.asarray(errors, np.float32)
    T, n = errors.shape
    speeds = np.zeros_like(errors) if speeds is None else np.asarray(speeds, np.float32)
    z = lambda *shape: np.zeros((T, n) + shape, np.float32)
    return Trajectory(z(3), z(3), z(9), z(2), errors, speeds, z(3), z(9), np.ones((T, n), bool))


def test_metrics_of_known_trajectories():
    T = 20
    settles = np.r_[np.linspace(0.1, 0.005, 10), np.full(10, 0.004)]  # held from step 10 on
    oscillates = np.where(np.arange(T) % 2 == 0, 0.005, 0.02)  # passes through the target: not held
    late = np.r_[np.full(15, 0.05), np.full(5, 0.002)]  # below 1 cm only for the last 5 steps
    never = np.full(T, 0.03)
    errors = np.stack([settles, oscillates, late, never], axis=1)
    speeds = np.tile([0.0, 0.3, 0.01, 0.0], (T, 1))
    targets = np.array([[0.1, 0.2], [0.0, 0.3], [-0.1, 0.4], [-0.2, 0.5]])
    metrics = reach_metrics.reach_metrics(trajectory(errors, speeds), targets, hold_steps=10)
    rows = metrics["targets"]
    assert [r["success"] for r in rows] == [True, False, False, False]
    assert [r["steps_to_1cm"] for r in rows] == [10, 1, 16, None]
    assert rows[2]["final_error_m"] == pytest.approx(0.002) and rows[2]["min_error_m"] == pytest.approx(0.002)
    assert rows[1]["final_speed_mps"] == pytest.approx(0.3) and rows[1]["min_error_m"] == pytest.approx(0.005)
    assert (rows[3]["x"], rows[3]["y"]) == (-0.2, 0.5)
    final = errors[-1]
    assert metrics["summary"] == pytest.approx({
        "success_rate": 0.25, "median_error_m": float(np.median(final)), "mean_error_m": float(final.mean()),
        "p95_error_m": float(np.percentile(final, 95)), "n": 4})
    # a 5-step hold counts the late arrival
    assert reach_metrics.reach_metrics(trajectory(errors), targets, hold_steps=5)["summary"]["success_rate"] == 0.5
    text = json.dumps(metrics, allow_nan=False)
    assert '"steps_to_1cm": null' in text
    diagnostics = reach_metrics.reach_diagnostics(trajectory(errors, speeds), targets, hold_steps=10)
    assert diagnostics["final_success_rate"] == 0.5 and diagnostics["reached_rate"] == 0.75
    assert diagnostics["median_steps_to_1cm"] == 10.0 and diagnostics["max_final_speed_mps"] == pytest.approx(0.3)
    json.dumps(diagnostics, allow_nan=False)


def test_unreachable_targets_are_flagged_and_left_out_of_the_summary():
    inside = np.asarray(jaxarm.endpoint(P, P.reference_posture_rad), np.float64)
    targets = np.array([inside, [5.0, 5.0], inside + [0.01, 0.0], [-3.0, 0.0], [0.0, 0.0]])
    assert reach_metrics.reachable(P, targets).tolist() == [True, False, True, False, False]  # (0, 0): the shoulder
    errors = np.tile([0.002, 6.3, 0.03, 2.3, 0.1], (12, 1))
    metrics = reach_metrics.reach_metrics(trajectory(errors), targets, hold_steps=5,
                                  reachable=reach_metrics.reachable(P, targets))
    assert [r["reachable"] for r in metrics["targets"]] == [True, False, True, False, False]
    assert metrics["summary"] == pytest.approx({"success_rate": 0.5, "median_error_m": 0.016, "mean_error_m": 0.016,
                                                "p95_error_m": 0.002 + 0.95 * 0.028, "n": 2, "n_unreachable": 3})
    assert "reachable" not in reach_metrics.reach_metrics(trajectory(errors), targets)["targets"][0]  # not asked: no flag
    with pytest.raises(ValueError, match="none of the 5 targets is reachable"):
        reach_metrics.reach_metrics(trajectory(errors), targets, reachable=np.zeros(5, bool))


def test_bad_trajectories_raise():
    errors = np.full((12, 2), 0.001)
    errors[5, 1] = np.nan
    with pytest.raises(ValueError, match="target 1"):
        reach_metrics.reach_metrics(trajectory(errors), np.zeros((2, 2)))
    with pytest.raises(ValueError, match="hold_steps"):
        reach_metrics.reach_metrics(trajectory(np.zeros((5, 2))), np.zeros((2, 2)), hold_steps=10)
    with pytest.raises(ValueError, match="targets"):
        reach_metrics.reach_metrics(trajectory(np.zeros((12, 2))), np.zeros((3, 2)))


def test_held_out_targets_are_deterministic_reachable_and_disjoint():
    training, _ = jaxarm.spread_targets(P, 31, 0.7, 0)
    targets = np.asarray(reach_metrics.held_out_targets(P, 40, seed=5, exclude=training, min_distance_m=0.03))
    assert targets.shape == (40, 2)
    np.testing.assert_array_equal(targets, np.asarray(reach_metrics.held_out_targets(P, 40, seed=5, exclude=training,
                                                                             min_distance_m=0.03)))
    distance = np.linalg.norm(targets[:, None] - np.asarray(training)[None], axis=-1)
    assert distance.min() >= 0.03
    reach_m = float(np.sum(np.asarray(P.link_lengths_m)))
    assert np.all(np.linalg.norm(targets, axis=1) < reach_m)
    assert not np.array_equal(targets, np.asarray(reach_metrics.held_out_targets(P, 40, seed=6)))
    with pytest.raises(ValueError, match="min_distance_m"):
        reach_metrics.held_out_targets(P, 10, exclude=training, min_distance_m=10.0)

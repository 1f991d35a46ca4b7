"""Reach metrics of closed-loop runs (`experiments.control.Trajectory`) and the held-out target set.

Per target: final_error_m (hand-target distance after the last control step),
min_error_m (the smallest distance after any step), final_speed_mps (hand speed after the last step),
steps_to_1cm (the first control step, counted from 1, after which the distance is below the tolerance;
null if it never is) and success: **held**, i.e. below the tolerance (1 cm) after each of the last
hold_steps (10) control steps, so an arm that oscillates through the target does not count.
Summary: success_rate (fraction held), median / mean / 95th-percentile of the final error, n. Targets may be
flagged `reachable` (`reachable`: some posture inside the joint limits puts the hand within 1 mm of them);
the summary then counts the reachable ones only (n) and the others apart (n_unreachable).
`reach_diagnostics` adds, for the paper-faithful variant, success at the last step only and the minimum error
reached, and the hand speeds. `reach_table` prints the results of a run's combinations as a text table.

Everything returned is plain Python (float, int, bool, None, lists, dicts): JSON-serialisable, no NaN.
A non-finite error (a diverged simulation) is reported as such: it raises, naming the target.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

import jaxarm

HOLD_STEPS = 10
TOLERANCE_M = 0.01
# A target is reachable if some posture inside the joint limits puts the hand this near: far below the reach
# tolerance (1 cm), far above the error of jaxarm.distance_to_workspace (about 1e-5 m, its tests).
REACHABLE_TOLERANCE_M = 0.001
# The held-out target set and the start postures (seeds apart from every training set's), and the least
# distance of a held-out target from every training target.
HELD_OUT_SEED, STARTS_SEED, MIN_DISTANCE_M = 12345, 777, 0.01
_sample_workspace = jax.jit(jaxarm.sample_workspace, static_argnums=(2, 3))
_distance_to_workspace = jax.jit(jaxarm.distance_to_workspace)


def _errors(trajectory, targets):
    errors = np.asarray(trajectory.error_m, np.float64)
    speeds = np.asarray(trajectory.speed_mps, np.float64)
    targets = np.asarray(targets, np.float64)
    if errors.ndim != 2 or targets.shape != (errors.shape[1], 2):
        raise ValueError(f"trajectory.error_m must have shape (T, n) and targets (n, 2); got "
                         f"{errors.shape} and {targets.shape}")
    bad = np.flatnonzero(~np.all(np.isfinite(errors), axis=0) | ~np.all(np.isfinite(speeds), axis=0))
    if bad.size:
        raise ValueError(f"non-finite error or speed in {bad.size} reaches (first: target {bad[0]} at "
                         f"{targets[bad[0]].tolist()}): the simulation diverged")
    return errors, speeds, targets


def _check_hold(errors, hold_steps, tolerance_m):
    if isinstance(hold_steps, bool) or not isinstance(hold_steps, int) or not 1 <= hold_steps <= errors.shape[0]:
        raise ValueError(f"hold_steps must be an integer in [1, {errors.shape[0]}] (the trajectory's steps), "
                         f"got {hold_steps!r}")
    if not tolerance_m > 0:
        raise ValueError(f"tolerance_m must be > 0, got {tolerance_m!r}")


def per_target(trajectory, targets, hold_steps=HOLD_STEPS, tolerance_m=TOLERANCE_M) -> list[dict]:
    """One dict per target: x, y, final_error_m, min_error_m, final_speed_mps, steps_to_1cm, success."""
    errors, speeds, targets = _errors(trajectory, targets)
    _check_hold(errors, hold_steps, tolerance_m)
    below = errors < tolerance_m
    held = np.all(below[-hold_steps:], axis=0)
    first = np.argmax(below, axis=0)
    rows = []
    for i in range(errors.shape[1]):
        rows.append({
            "x": float(targets[i, 0]),
            "y": float(targets[i, 1]),
            "final_error_m": float(errors[-1, i]),
            "min_error_m": float(errors[:, i].min()),
            "final_speed_mps": float(speeds[-1, i]),
            "steps_to_1cm": int(first[i]) + 1 if below[:, i].any() else None,
            "success": bool(held[i]),
        })
    return rows


def summarise(rows: list[dict]) -> dict:
    """{success_rate, median_error_m, mean_error_m, p95_error_m, n} of `per_target` rows (final errors)."""
    if not rows:
        raise ValueError("no reaches to summarise")
    final = np.array([r["final_error_m"] for r in rows])
    return {
        "success_rate": float(np.mean([r["success"] for r in rows])),
        "median_error_m": float(np.median(final)),
        "mean_error_m": float(np.mean(final)),
        "p95_error_m": float(np.percentile(final, 95)),
        "n": len(rows),
    }


def reachable(p, targets, tolerance_m=REACHABLE_TOLERANCE_M) -> np.ndarray:
    """(n,) bool: whether some posture inside the joint limits of arm `p` puts the hand within `tolerance_m` of
    each target (n, 2) m (`jaxarm.distance_to_workspace`)."""
    distance, _ = _distance_to_workspace(p, jnp.asarray(targets, p.dtype).reshape(-1, 2))
    return np.asarray(distance) <= tolerance_m


def nearest_reachable_point(p, target) -> np.ndarray:
    """(2,) m: the point of arm `p`'s workspace nearest to `target` (2,) m (a hand position inside the joint
    limits), for an error that tells where the arm can reach."""
    _, posture = _distance_to_workspace(p, jnp.asarray(target, p.dtype).reshape(1, 2))
    return np.asarray(jaxarm.endpoint(p, posture[0]))


def reach_metrics(trajectory, targets, hold_steps=HOLD_STEPS, tolerance_m=TOLERANCE_M, reachable=None) -> dict:
    """{"targets": per-target rows, "summary": their summary} (module docstring) for a `Trajectory` of
    fields (T, n, ...) and targets (n, 2) m. With `reachable` (n,) bool, every row gets "reachable" and the
    summary is over the reachable targets (n of them) and has n_unreachable."""
    rows = per_target(trajectory, targets, hold_steps, tolerance_m)
    if reachable is None:
        return {"targets": rows, "summary": summarise(rows)}
    reachable = np.asarray(reachable, bool)
    if reachable.shape != (len(rows),):
        raise ValueError(f"reachable must have shape ({len(rows)},), got {reachable.shape}")
    for row, ok in zip(rows, reachable):
        row["reachable"] = bool(ok)
    if not reachable.any():
        raise ValueError(f"none of the {len(rows)} targets is reachable: no summary")
    summary = summarise([row for row in rows if row["reachable"]])
    return {"targets": rows, "summary": {**summary, "n_unreachable": int((~reachable).sum())}}


def reach_diagnostics(trajectory, targets, hold_steps=HOLD_STEPS, tolerance_m=TOLERANCE_M) -> dict:
    """More summary numbers for the same reaches:

    final_success_rate: fraction below the tolerance after the last step (a snapshot, no hold);
    reached_rate: fraction below it after some step; median_min_error_m, p95_min_error_m;
    median_steps_to_1cm over the reaches that got there (null if none did); median_final_speed_mps and
    max_final_speed_mps; jitter_m: median over reaches of the largest error over the last hold_steps.
    """
    errors, speeds, _ = _errors(trajectory, targets)
    _check_hold(errors, hold_steps, tolerance_m)
    below = errors < tolerance_m
    reached = below.any(axis=0)
    steps = (np.argmax(below, axis=0) + 1)[reached]
    minimum = errors.min(axis=0)
    return {
        "final_success_rate": float(np.mean(below[-1])),
        "reached_rate": float(np.mean(reached)),
        "median_min_error_m": float(np.median(minimum)),
        "p95_min_error_m": float(np.percentile(minimum, 95)),
        "median_steps_to_1cm": float(np.median(steps)) if steps.size else None,
        "median_final_speed_mps": float(np.median(speeds[-1])),
        "max_final_speed_mps": float(np.max(speeds[-1])),
        "jitter_m": float(np.median(errors[-hold_steps:].max(axis=0))),
        "n": int(errors.shape[1]),
    }


def held_out_targets(p, n, seed=HELD_OUT_SEED, exclude=None, min_distance_m=MIN_DISTANCE_M, range_fraction=0.7):
    """(n, 2) reachable targets in m, disjoint from `exclude` (k, 2): the hands of random postures drawn
    uniformly from the middle `range_fraction` of each joint's range (`jaxarm.sample_workspace`, seeded by
    `seed`), skipping every candidate within `min_distance_m` of a point of `exclude` (e.g. the training
    targets). Deterministic for a given seed."""
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"n must be an integer >= 1, got {n!r}")
    exclude = np.zeros((0, 2)) if exclude is None else np.asarray(exclude, np.float64).reshape(-1, 2)
    hands, _ = _sample_workspace(p, jax.random.PRNGKey(seed), 4 * n + 64, float(range_fraction))
    hands = np.asarray(hands, np.float64)
    if exclude.size:
        distance = np.linalg.norm(hands[:, None, :] - exclude[None, :, :], axis=-1).min(axis=1)
        hands = hands[distance >= min_distance_m]
    if hands.shape[0] < n:
        raise ValueError(f"only {hands.shape[0]} candidates are at least {min_distance_m} m from the excluded "
                         f"targets; lower min_distance_m or exclude fewer")
    return jnp.asarray(hands[:n], p.dtype)


def start_postures(p, n, seed=STARTS_SEED, range_fraction=0.7, include_reference=True):
    """(n, 3) start postures in rad: the reference posture first (if include_reference), then random
    postures uniform in the middle `range_fraction` of each joint's range (the design study's 5 starts)."""
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"n must be an integer >= 1, got {n!r}")
    lower, upper = jaxarm.posture_bounds(p, range_fraction)
    random = jax.random.uniform(jax.random.PRNGKey(seed), (n, 3), p.dtype, lower, upper)
    if include_reference:
        random = jnp.concatenate([p.reference_posture_rad[None], random[:n - 1]])
    return random


def evaluation_reaches(p, targets, starts, extra_target):
    """The batch of a run's evaluation: every start posture (k, 3) rad to every held-out target (n, 2) m,
    start-major (reach i: start i // n, target i % n), then one reach from the reference posture to
    `extra_target` (2,) m (the figures' reach); all from rest. Returns (start ArmState, targets (k n + 1, 2))."""
    targets, starts = np.asarray(targets, np.float64), np.asarray(starts, np.float64)
    n = len(targets)
    all_targets = np.concatenate([np.tile(targets, (len(starts), 1)), np.asarray(extra_target, np.float64)[None]])
    theta = np.concatenate([np.repeat(starts, n, axis=0), np.asarray(p.reference_posture_rad)[None]])
    start = jaxarm.ArmState(jnp.asarray(theta, p.dtype), jnp.zeros((len(theta), 3), p.dtype),
                            jnp.zeros((len(theta), 9), p.dtype))
    return start, all_targets


def summary_line(result: dict) -> str:
    """One combination's evaluation result (metrics.json `reach`) on one line, every number (log.txt)."""
    if "error" in result:
        return result["error"]
    s, d = result["summary"], result["diagnostics"]
    steps = "-" if d["median_steps_to_1cm"] is None else f"{d['median_steps_to_1cm']:.0f}"
    return (f"held {100 * s['success_rate']:.1f} %, median {1e3 * s['median_error_m']:.2f} mm, mean "
            f"{1e3 * s['mean_error_m']:.2f} mm, p95 {1e3 * s['p95_error_m']:.2f} mm, at last step "
            f"{100 * d['final_success_rate']:.1f} %, min error {1e3 * d['median_min_error_m']:.2f} mm, steps to "
            f"1 cm {steps}, end speed {1e3 * d['median_final_speed_mps']:.1f} mm/s (n = {s['n']})")


def reach_table(metrics: dict) -> str:
    """The reach summary of every combination as a text table."""
    lines = [f"{'combination':26s} {'held %':>7s} {'last %':>7s} {'median mm':>10s} {'mean mm':>8s} {'p95 mm':>8s} "
             f"{'min mm':>7s} {'steps 1cm':>9s} {'end mm/s':>8s} {'n':>5s}"]
    for combination, result in metrics.get("reach", {}).items():
        if "error" in result:
            lines.append(f"{combination:26s} {result['error']}")
            continue
        s, d = result["summary"], result["diagnostics"]
        steps = "-" if d["median_steps_to_1cm"] is None else f"{d['median_steps_to_1cm']:.0f}"
        lines.append(f"{combination:26s} {100 * s['success_rate']:7.1f} {100 * d['final_success_rate']:7.1f} "
                     f"{1e3 * s['median_error_m']:10.2f} {1e3 * s['mean_error_m']:8.2f} {1e3 * s['p95_error_m']:8.2f} "
                     f"{1e3 * d['median_min_error_m']:7.2f} {steps:>9s} {1e3 * d['median_final_speed_mps']:8.1f} "
                     f"{s['n']:5d}")
    lines.append(REACH_TABLE_LEGEND)
    return "\n".join(lines)


REACH_TABLE_LEGEND = (
    "held %: below the tolerance for each of the last hold_steps steps; last %: below it at the last step\n"
    "median / mean / p95 mm: error at the last step; min mm: median of each reach's smallest error\n"
    "steps 1cm: median control steps to first come within 1 cm; end mm/s: median hand speed at the end")

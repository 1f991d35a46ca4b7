"""The paper's system end to end with the recommended settings, measured on held-out targets (issue 4, §7).

Trains, with jaxneat (pure evolution, no gradients):
- the Position-Angle network on the paper's set (`datasets.position_angle_paper`), inputs theta and the target
  offset in the three link frames (`tasks.PA_FEATURES`), regression fitness (`tasks.RegressionTask`);
- the Angle-Activation network of the working design: inputs the commanded fibre-length change and the fibre
  velocities (`tasks.AA_FEATURES`), closed-loop fitness on `datasets.closed_loop_reaches`
  (`tasks.ClosedLoopTask`, damped least-squares Position-Angle stage in the loop);
- with --paper, the paper-faithful pair as well: Position-Angle with the paper's inputs (theta, target offset
  in the base frame) and the paper's NEAT settings, Angle-Activation on the paper's 3^9 grid
  (`datasets.angle_activation_paper`, inputs l, v, dtheta, sigmoid outputs x the calibrated max).

Then reaches the held-out targets (60 from rest at the reference posture, 60 steps, MSAP epsilon 2 mm; also
epsilon 0 and four more start postures) with: the classical reference; NEAT PA + classical AA (G1); NEAT PA +
NEAT AA (G2); the paper-faithful pair. Prints one line per controller and writes everything to --out as JSON.

Run: ``python -m experiments.studies.neat_reach --budget quick`` (or ``paper``, ``--paper``, ``--seed N``).
Budgets (generations x population): quick: PA 100 x 150, AA 40 x 100 on 16 reaches; paper: PA 300 x 150,
AA 150 x 150 on 24 reaches; the paper-faithful runs use 150 generations of 150 (the paper's Table I budget).

Measured (seed 0, float32, 2 CPU cores shared with other jobs, load 2-6; 60 held-out targets from rest at the
reference posture, 60 steps; "held" = below 1 cm over the last 10 steps; epsilon 2 mm unless noted):

| controller | held | median | p95 | last step | ever < 1 cm | median min error | epsilon 0 held / median | 4 other starts held |
|---|---|---|---|---|---|---|---|---|
| classical reference | 100 % | 0.90 mm | 1.6 mm | 100 % | 100 % | 0.56 mm | 100 % / 0.01 mm | 98-100 % |
| G1 paper budget: NEAT PA + classical AA | 100 % | 0.97 mm | 1.8 mm | 100 % | 100 % | 0.61 mm | 100 % / 0.56 mm | 98-100 % |
| G1 quick budget | 100 % | 1.33 mm | 2.0 mm | 100 % | 100 % | 1.04 mm | 100 % / 1.28 mm | 95-100 % |
| G2 paper budget: NEAT PA + NEAT AA | 93.3 % | 4.30 mm | 9.8 mm | 95.0 % | 100 % | 1.50 mm | 91.7 % / 4.29 mm | 88-93 % |
| same AA with the DLS PA stage | 93.3 % | 3.80 mm | 10.2 mm | 93.3 % | 100 % | 1.22 mm | 91.7 % / 3.48 mm | 82-95 % |
| G2 quick budget | 71.7 % | 4.02 mm | 34 mm | 73.3 % | 91.7 % | 1.35 mm | 73.3 % / 4.06 mm | 38-75 % |
| paper-faithful PA + AA (grid) | 0 % | 99.7 mm | 375 mm | 0 % | 33.3 % | 15.7 mm | 0 % / 99.7 mm | 0 % |
| DLS PA + paper-faithful AA | 0 % | 58.2 mm | 174 mm | 5.0 % | 60.0 % | 7.7 mm | 0 % / 58.2 mm | 0 % |

Best fitness / hidden nodes / enabled connections / training time: paper budget PA 0.802 / 10 / 54 / 73 s, AA
0.701 / 5 / 173 / 907 s, paper-faithful PA 0.576 / 0 / 5 / 23 s, paper-faithful AA 0.442 / 5 / 193 / 48 s;
quick budget PA 0.774 / 6 / 41 / 30 s, AA 0.728 / 0 / 168 / 100 s. Wall time: quick 195 s, paper (with
--paper) 1209 s. The table's PA rows were measured with unweighted regression; with `near_target_weights`
(now used, and the runner's default `near_target_boost = 4`) the G1 quick-budget row became 100 % held,
1.01 mm median, 2.0 mm p95, 0.81 mm at epsilon 0 (`--budget quick --pa-only`, PA fitness 0.757, 2 hidden, 12 s). Single runs: an AA run with the paper budget's settings but 120 generations (and other
compiled shapes, so a different evolution) gave 95 % held, 2.7 mm with the DLS stage.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import time

import numpy as np

import jaxarm
from experiments import control, datasets, features, reach, reference, tasks
from jaxneat.config import NEATConfig
from jaxneat.evaluate import genome_network
from jaxneat.neat import NEAT
from jaxneat.report import Reporter

BUDGETS = {
    "quick": dict(pa_generations=100, pa_pop=150, aa_generations=40, aa_pop=100, n_long=6, n_short=10),
    "paper": dict(pa_generations=300, pa_pop=150, aa_generations=150, aa_pop=150, n_long=8, n_short=16),
}
PAPER_GENERATIONS = 150


class Progress(Reporter):
    """One line every `every` generations, with the task's components."""

    def __init__(self, name, task, every=10):
        self.name, self.task, self.every, self.start_time = name, task, every, time.perf_counter()

    def generation(self, neat, state, info):
        if info["generation"] % self.every == 0:
            lower_is_better = ("wmse", "nrmse", "mean_final_error_m")
            extra = " ".join(f"{k} {np.nanmin(v) if k in lower_is_better else np.nanmax(v):.4g}"
                             for k, v in self.task.components.items() if k != "nonfinite")
            print(f"  {self.name} gen {info['generation']:4d} best {info['best_fitness']:.4f} "
                  f"mean {info['mean_fitness']:.4f} species {info['num_species']} hidden {info['best_hidden_nodes']} "
                  f"| {extra} | {time.perf_counter() - self.start_time:.0f} s", flush=True)


def evolve(name, config, task, generations, seed):
    neat = NEAT(config)
    start = time.perf_counter()
    result = neat.run(task, generations, reporters=[Progress(name, task)], seed=seed)
    best = result.best
    print(f"  {name}: best fitness {best.fitness:.4f}, {best.num_hidden} hidden, {best.num_enabled} enabled "
          f"connections, {time.perf_counter() - start:.0f} s", flush=True)
    info = {"best_fitness": best.fitness, "hidden_nodes": best.num_hidden, "enabled_connections": best.num_enabled,
            "generations": generations, "population": config.pop_size,
            "training_seconds": time.perf_counter() - start}
    return genome_network(best, neat.activations), info


def measure(p, name, position_angle, angle_activation, targets, starts, results):
    """Reach `targets` from each start (first: the reference posture) at epsilon 2 mm (and 0 from the first)."""
    rows = {}
    for label, start, epsilon_m in [("eps2mm", starts[0], 0.002), ("eps0", starts[0], 0.0)] + [
            (f"start{k}", s, 0.002) for k, s in enumerate(starts[1:], 1)]:
        traj = control.run_reaches(p, position_angle, angle_activation, jaxarm.rest_state(p, start), targets, 60,
                                   epsilon_m)
        rows[label] = {"summary": reach.reach_metrics(traj, targets)["summary"],
                       "diagnostics": reach.reach_diagnostics(traj, targets)}
    s, d = rows["eps2mm"]["summary"], rows["eps2mm"]["diagnostics"]
    others = np.mean([rows[k]["summary"]["success_rate"] for k in rows if k.startswith("start")])
    print(f"{name:34s} held {100 * s['success_rate']:5.1f} %  median {1e3 * s['median_error_m']:6.2f} mm  "
          f"p95 {1e3 * s['p95_error_m']:6.1f} mm  last-step {100 * d['final_success_rate']:5.1f} %  "
          f"ever {100 * d['reached_rate']:5.1f} %  min-median {1e3 * d['median_min_error_m']:6.2f} mm | eps 0: "
          f"{100 * rows['eps0']['summary']['success_rate']:5.1f} % {1e3 * rows['eps0']['summary']['median_error_m']:6.2f} mm"
          f" | other starts held {100 * others:5.1f} %", flush=True)
    results[name] = rows


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--budget", choices=BUDGETS, default="quick")
    parser.add_argument("--paper", action="store_true", help="also train and measure the paper-faithful pair")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--pa-only", action="store_true", help="stop after the Position-Angle net (G1)")
    parser.add_argument("--out", type=pathlib.Path, default=None)
    args = parser.parse_args()
    budget = BUDGETS[args.budget]
    wall = time.perf_counter()
    p = jaxarm.default_params()
    results = {"budget": args.budget, "seed": args.seed, "training": {}}

    pa_set = datasets.position_angle_paper(p, seed=args.seed)
    pa_features = tasks.pa_features(p)
    targets = reach.held_out_targets(p, 60, exclude=np.asarray(pa_set.meta["params"]["targets_m"]))
    starts = np.asarray(reach.start_postures(p, 5))
    print(f"datasets and targets: {time.perf_counter() - wall:.0f} s", flush=True)

    measure(p, "classical reference", *reference.reference_controller(p), targets, starts, results)

    pa_task = tasks.RegressionTask(pa_set, pa_features, weights=tasks.near_target_weights(pa_set))
    pa_net, results["training"]["position_angle"] = evolve(
        "PA", tasks.pa_neat_config(pa_features, pop_size=budget["pa_pop"]), pa_task, budget["pa_generations"],
        args.seed)
    pa_policy = control.network_policy(pa_net, pa_features, p)
    measure(p, "G1: NEAT PA + classical AA", pa_policy, reference.classical_policy(p), targets, starts, results)
    if args.pa_only:
        return finish(args, results, wall)

    reaches = datasets.closed_loop_reaches(p, n_long=budget["n_long"], n_short=budget["n_short"], seed=999 + args.seed)
    aa_features = tasks.aa_features(p)
    aa_task = tasks.ClosedLoopTask.from_dataset(p, reference.dls_policy(p), aa_features, reaches)
    aa_net, results["training"]["angle_activation"] = evolve(
        "AA", tasks.aa_neat_config(aa_features, pop_size=budget["aa_pop"]), aa_task, budget["aa_generations"],
        args.seed)
    aa_policy = control.network_policy(aa_net, aa_features, p)
    measure(p, "G2: NEAT PA + NEAT AA (working)", pa_policy, aa_policy, targets, starts, results)
    measure(p, "    DLS PA + NEAT AA", reference.dls_policy(p), aa_policy, targets, starts, results)

    if args.paper:
        paper_pa_features = features.PositionAngleFeatures.for_arm(p)
        paper_pa_net, results["training"]["paper_position_angle"] = evolve(
            "paper PA", NEATConfig.preset("paper", num_inputs=paper_pa_features.num_inputs, num_outputs=3,
                                          output_activation="tanh"),
            tasks.RegressionTask(pa_set, paper_pa_features), PAPER_GENERATIONS, args.seed)
        grid = datasets.angle_activation_paper(p, seed=args.seed)
        paper_aa_features = features.AngleActivationFeatures.for_arm(
            p, inputs=features.PAPER_AA_INPUTS, excitation_scale=grid.meta["params"]["max_excitation"])
        paper_aa_net, results["training"]["paper_angle_activation"] = evolve(
            "paper AA", NEATConfig.preset("paper", num_inputs=paper_aa_features.num_inputs, num_outputs=9),
            tasks.RegressionTask(grid, paper_aa_features), PAPER_GENERATIONS, args.seed)
        paper_pa = control.network_policy(paper_pa_net, paper_pa_features, p)
        paper_aa = control.network_policy(paper_aa_net, paper_aa_features, p)
        measure(p, "paper: NEAT PA + NEAT AA (grid)", paper_pa, paper_aa, targets, starts, results)
        measure(p, "    DLS PA + paper NEAT AA", reference.dls_policy(p), paper_aa, targets, starts, results)

    finish(args, results, wall)


def finish(args, results, wall):
    results["wall_seconds"] = time.perf_counter() - wall
    print(f"wall time {results['wall_seconds']:.0f} s", flush=True)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(results, indent=1, allow_nan=False))


if __name__ == "__main__":
    main()

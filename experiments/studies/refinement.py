"""What the gradient refinement of a closed-loop Angle-Activation net did, paired: every seed's net before the
refinement (the best genome of its last NEAT stage) and its controller (the refined net, or the evolved one
where the refinement did not score higher), each with the run's Position-Angle stage, on the reaches of the
run's own evaluation (its held-out targets from its start postures, read from its metrics.json).

Prints per seed held % and median error of both, and the mean with the half width of the 95 % t interval
over seeds (`experiments.stats.mean_ci`). Both nets run in the program of the run's evaluation (its pairs, as
it built them), so the controller's row is the run's own evaluation again, to the bit on the machine and
versions the run was made with.

    python -m experiments.studies.refinement RUN_DIR [--controller angle_activation_working] [--position-angle neat_pa]
"""

from __future__ import annotations

import argparse
import pathlib
import sys

import jax.numpy as jnp
import numpy as np

from experiments import compile_cache, control, reach_metrics, seeds
from experiments.reach_experiment import (AA_SOURCES, PA_SOURCES, combination_parts, config_of, evaluation_pairs,
                                          figure_target, policy)
from experiments.runfolder import METRICS, RunError, read_json
from experiments.stats import mean_ci
from experiments.training import arm_params, stage_key


def seed_folders(folder) -> list[tuple[int, pathlib.Path]]:
    """(seed, folder) of every seed of a run: its `seeds/seedS` folders, or the folder itself."""
    folder = pathlib.Path(folder)
    config = config_of(folder)
    if config.seeds:
        return [(seed, seeds.seed_folder(folder, seed)) for seed in config.seeds]
    return [(config.seed, folder)]


def compare(folder, controller: str = "angle_activation_working", position_angle: str = "neat_pa") -> dict:
    """{"evolved": summary, "controller": summary, "refine": the refinement's record} of one seed's folder,
    summaries as in metrics.json's reach results (`reach_metrics.reach_metrics`)."""
    folder = pathlib.Path(folder)
    config = config_of(folder)
    record_path = folder / "controllers" / f"{controller}.refine.json"
    if not record_path.exists():
        raise RunError(f"{folder}: no refinement of {controller} ({record_path} is missing)")
    stages = getattr(config.controllers, controller).stages
    evolved_path = folder / "controllers" / f"{controller}.{stage_key(len(stages) - 1, stages[-1])}.genome.json"
    p = arm_params(config)
    ev = config.evaluation
    evaluation = read_json(folder / METRICS).get("evaluation")
    if evaluation is None:
        raise RunError(f"{folder}: not evaluated yet (its evaluate stage has not run; resume the run to finish it)")
    start, targets = reach_metrics.evaluation_reaches(p, evaluation["targets_m"], evaluation["start_postures_rad"],
                                                      figure_target(p, config))
    source = next(name for name, c in AA_SOURCES.items() if c == controller)
    # The pairs of the run's evaluation (`reach_experiment.evaluation_pairs`): the evolved net runs in the
    # evaluation's compiled program with its own parameters, and the controller reruns it.
    parts = [combination_parts(c) for c in ev.combinations]
    if (position_angle, source) not in parts:  # a pair the run did not evaluate: a program of its own
        parts.append((position_angle, source))
    index = parts.index((position_angle, source))
    evolved = policy(folder, config, p, source, chosen=evolved_path)
    held_out = slice(0, len(targets) - 1)  # the last reach is the figures' one, as in the evaluation
    result = {"refine": read_json(record_path)}
    for label, replaced in (("evolved", {source: evolved}), ("controller", None)):
        pa_stage, aa_stage = evaluation_pairs(folder, config, p, parts, replaced)[index]
        traj = control.run_reaches(p, pa_stage, aa_stage, start, jnp.asarray(targets, p.dtype), ev.steps, ev.epsilon_m)
        traj = type(traj)(*(np.asarray(field)[:, held_out] for field in traj))
        result[label] = reach_metrics.reach_metrics(traj, targets[held_out], ev.hold_steps, ev.tolerance_m)["summary"]
    return result


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run_dir", help="a reach run folder (one seed or several)")
    parser.add_argument("--controller", default="angle_activation_working",
                        choices=("angle_activation_working", "angle_activation_recurrent"))
    parser.add_argument("--position-angle", default="neat_pa", choices=sorted(PA_SOURCES))
    compile_cache.add_argument(parser)
    args = parser.parse_args(argv)
    compile_cache.configure(args)
    try:
        rows = [(seed, compare(folder, args.controller, args.position_angle))
                for seed, folder in seed_folders(args.run_dir)]
    except RunError as error:
        sys.exit(f"python -m experiments.studies.refinement: error: {error}")
    print(f"{args.position_angle} + {args.controller}, on each seed's held-out evaluation reaches")
    print(f"{'seed':>4} | {'reaches':>7} | {'evolved held %':>14} | {'median mm':>9} | {'controller held %':>17} | "
          f"{'median mm':>9} | refined net kept")
    for seed, row in rows:
        e, c = row["evolved"], row["controller"]
        print(f"{seed:>4} | {e['n']:>7} | {100 * e['success_rate']:>14.2f} | {1e3 * e['median_error_m']:>9.2f} | "
              f"{100 * c['success_rate']:>17.2f} | {1e3 * c['median_error_m']:>9.2f} | {row['refine']['accepted']}")
    if len(rows) > 1:
        cells = []
        for label in ("evolved", "controller"):
            for key, scale in (("success_rate", 100), ("median_error_m", 1e3)):
                stats = mean_ci([scale * row[label][key] for _, row in rows])
                cells.append(f"{stats['mean']:.2f} ± {stats['ci']:.2f}")
        print(f"mean ± 95 % CI over {len(rows)} seeds: evolved held {cells[0]} %, median {cells[1]} mm; "
              f"controller held {cells[2]} %, median {cells[3]} mm")


if __name__ == "__main__":
    main()

"""Seeds as an axis of a reach experiment: the whole experiment once per seed, and statistics over seeds.

A reach config with ``seeds = [0, 1, 2, 3, 4]`` runs the experiment (datasets, every controller's training,
the evaluation, the figures) once per seed, each in a run folder of its own, ``seeds/seedN/`` below the run
folder, with NEAT seed N (each controller adds its own offset, as in a one-seed run). Every seed folder is a
complete run: it resumes on its own (a resumed multi-seed run skips the seeds that are complete and
continues the others where they stopped), and ``show`` and ``reach`` work on it alone. The training sets and
the held-out targets have seeds of their own, so every seed trains on the same sets and is evaluated on the
same reaches: the spread over seeds is the spread of NEAT itself. Divided among N processes
(``experiments.shares``), process i runs the seeds i, i + N, ... of the list and process 0, once every seed
folder is complete, the statistics.

The run folder's metrics.json gets ``seeds``, ``per_seed`` (per seed: its folder, and per combination the
held fraction, median and p95 error) and ``reach_over_seeds`` (per combination and quantity: the values of
every seed, their mean, the half width of the 95 % Student t interval and n); ``reach_seeds.md`` holds the
same as a table (``show`` prints it).
"""

from __future__ import annotations

import dataclasses
import pathlib
import shlex

import numpy as np

from experiments import reach_experiment, reach_metrics, runfolder, stats
from experiments.shares import Share, SharesIncomplete, poll
from jaxneat.genome_io import write_atomically

SEEDS_DIR = "seeds"
TABLE = "reach_seeds.md"
# Reported over seeds: (key in a combination's summary, column name, scale to the unit of the table)
QUANTITIES = (("success_rate", "held %", 100.0), ("median_error_m", "median mm", 1e3),
              ("p95_error_m", "p95 mm", 1e3))


def seed_folder(folder, seed: int) -> pathlib.Path:
    return pathlib.Path(folder) / SEEDS_DIR / f"seed{seed}"


def run_reach(rf: runfolder.RunFolder, config, budget) -> None:
    """The "reach" experiment: one run (no ``seeds`` key) or one run per seed and the statistics over them.
    Divided among processes (``rf.share``, `experiments.shares`), this process runs its seeds (the k-th
    seed belongs to process k mod N), then waits for the others' seed folders to be complete."""
    if not config.seeds:
        reach_experiment.run_reach(rf, config, budget)
        return
    share = rf.share
    for seed in own_seeds(config, share):
        run_seed(rf, config, seed, budget)
    if share.count > 1:
        wait_for_seeds(rf, config)
    per_seed = [seed_results(rf.path, seed) for seed in config.seeds]
    rf.metrics["seeds"] = list(config.seeds)
    rf.metrics["per_seed"] = per_seed
    rf.metrics["reach_over_seeds"] = over_seeds(per_seed, config.evaluation.combinations)
    table = seeds_table(rf.metrics["reach_over_seeds"], per_seed)
    write_atomically(rf.file(TABLE), table.encode())
    # The seeds' own stages, all sessions: the run folder's wall time (metrics.json wall_s) counts them.
    rf.metrics["stages"]["seeds"] = {"wall_s": sum(row["wall_s"] for row in per_seed)}
    rf.save()
    rf.say(f"reach over {len(per_seed)} seeds (mean ± 95 % t interval):\n{table}")


def own_seeds(config, share: Share) -> list[int]:
    """The seeds of ``config.seeds`` this process runs."""
    return [config.seeds[k] for k in share.runs(len(config.seeds))]


def seed_complete(folder, seed: int) -> bool:
    path = seed_folder(folder, seed) / runfolder.METRICS
    return path.exists() and runfolder.read_json(path)["complete"]


def run_seed(rf: runfolder.RunFolder, config, seed: int, budget, say=None) -> None:
    """Seed ``seed``'s complete run in its folder ``seeds/seedN/`` (continued if begun, skipped if complete);
    ``say``: where its start and end lines go (default ``rf.say``)."""
    say = rf.say if say is None else say
    folder = seed_folder(rf.path, seed)
    sub = runfolder.RunFolder(folder, lambda line, seed=seed: rf.echo(f"[seed {seed}] {line}"))
    if sub.metrics is not None and sub.metrics["complete"]:
        say(f"seed {seed}: complete before, skipped ({rf.relative(folder)})")
        return
    seed_config = dataclasses.replace(config, seed=seed, seeds=())
    runfolder.prepare(folder, seed_config, config_name=f"{rf.metrics['config_name']} seed {seed}",
                      source=rf.metrics["source"], source_text=(rf.path / runfolder.CONFIG_FILE).read_text(),
                      assignments=rf.metrics["overrides"] + [f"seed={seed}", "seeds=[]"],
                      resume=sub.metrics is not None)
    sub = runfolder.RunFolder(folder, sub.echo)
    reach_experiment.run_reach(sub, seed_config, budget)
    sub.metrics["complete"] = True
    sub.save()
    say(f"seed {seed}: complete ({rf.relative(folder)})")


def wait_for_seeds(rf: runfolder.RunFolder, config) -> None:
    """Process 0: until every seed folder is complete (``SharesIncomplete`` after ``rf.share.wait_s``)."""
    share = rf.share
    missing = lambda: [seed for seed in config.seeds if not seed_complete(rf.path, seed)]
    if missing():
        rf.say(f"waiting for the other processes' seeds {missing()} (up to {share.wait_s:g} s)")
    if poll(lambda: None if missing() else True, share.wait_s) is None:
        owner = {seed: k % share.count for k, seed in enumerate(config.seeds)}
        commands = "; ".join(f"seed {seed}: {share_command(rf, owner[seed])}" for seed in missing())
        raise SharesIncomplete(f"the seeds {missing()} were not complete after {share.wait_s:g} s; finish them "
                               f"({commands}), then rerun process 0 with --resume")


def share_command(rf: runfolder.RunFolder, process: int) -> str:
    """The command that continues process ``process``'s share of the run in ``rf``."""
    return shlex.join(["python", "-m", "experiments", "run", rf.metrics["source"], "--out", str(rf.path),
                       "--num-processes", str(rf.share.count), "--process-id", str(process), "--resume"])


def run_share(folder, config, share: Share, resume: bool, echo=print) -> None:
    """Process ``share.index`` > 0 of a multi-seed reach run divided among processes: waits for process 0 to
    create the run folder, checks that it runs the same config, then runs its seeds."""
    folder = pathlib.Path(folder)
    if not (folder / runfolder.METRICS).exists():
        echo(f"[seeds] process {share.index}: waiting for process 0's run folder {folder}")
    if poll(lambda: True if (folder / runfolder.METRICS).exists() else None, share.wait_s) is None:
        raise runfolder.RunError(f"{folder}: process 0 did not create the run folder within {share.wait_s:g} s "
                                 "(start process 0 with the same command and --process-id 0)")
    runfolder.check_same_config(folder, config, f"process {share.index}")
    rf = runfolder.RunFolder(folder, echo, share)
    mine = own_seeds(config, share)
    begun = [seed for seed in mine if (seed_folder(folder, seed) / runfolder.METRICS).exists()]
    if begun and not resume:
        raise runfolder.RunError(f"{seed_folder(folder, begun[0])} exists: pass --resume to continue this "
                                 "process's seeds")
    for seed in mine:  # its lines to `echo` alone: the run folder's log.txt is process 0's
        run_seed(rf, config, seed, runfolder.Budget(None), echo)
    echo(f"[seeds] process {share.index}: seeds {mine} complete")


def seed_results(folder, seed: int) -> dict:
    """One seed's row of ``per_seed``: its folder, its controllers' fitness and its reach summaries."""
    metrics = runfolder.read_json(seed_folder(folder, seed) / runfolder.METRICS)
    reach_rows = {}
    for combination, result in metrics.get("reach", {}).items():
        reach_rows[combination] = ({"error": result["error"]} if "error" in result else
                                   {key: result["summary"][key] for key, _, _ in QUANTITIES} | {"n": result["summary"]["n"]})
    return {"seed": seed, "folder": f"{SEEDS_DIR}/seed{seed}", "wall_s": metrics["wall_s"],
            "controllers": {name: c["best_fitness"] for name, c in metrics.get("controllers", {}).items()},
            "reach": reach_rows}


def over_seeds(per_seed: list[dict], combinations) -> dict:
    """Per combination and quantity: every seed's value, their mean and 95 % t interval (seeds whose
    simulation diverged count as failed: held 0, errors infinite, and are named in ``diverged_seeds``)."""
    result = {}
    for combination in combinations:
        rows = [row["reach"][combination] for row in per_seed]
        diverged = [row["seed"] for row, r in zip(per_seed, rows) if "error" in r]
        entry = {"diverged_seeds": diverged}
        for key, _, _ in QUANTITIES:
            values = [0.0 if "error" in r and key == "success_rate" else r.get(key, float("inf")) for r in rows]
            summary = stats.mean_ci(values)
            entry[key] = {"values": values, "mean": float(summary["mean"]), "ci": float(summary["ci"]),
                          "n": summary["n"]}
        result[combination] = entry
    return result


def _cell(entry: dict, scale: float) -> str:
    mean, ci = scale * entry["mean"], scale * entry["ci"]
    if not np.isfinite(mean):
        return "diverged"
    return f"{mean:.2f} ± {ci:.2f}" if np.isfinite(ci) else f"{mean:.2f} ± n/a"


def seeds_table(over: dict, per_seed: list[dict]) -> str:
    """Markdown: per combination the mean ± 95 % interval of each quantity, and every seed's held %."""
    seeds = [row["seed"] for row in per_seed]
    header = ["combination"] + [name for _, name, _ in QUANTITIES] + [f"held % seed {s}" for s in seeds]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for combination, entry in over.items():
        held = [f"{100 * v:.1f}" for v in entry["success_rate"]["values"]]
        cells = [_cell(entry[key], scale) for key, _, scale in QUANTITIES]
        lines.append("| " + " | ".join([combination, *cells, *held]) + " |")
    return "\n".join(lines) + "\n"


def reach_targets(folder, targets, steps: int | None = None, combination: str = "neat_pa+neat_aa_working") -> dict:
    """``reach_experiment.reach_targets`` for a run of one seed or of several. For several, ``per_seed`` holds each
    seed's {"seed", "targets", "summary"}, and the top-level ``targets`` and ``summary`` are the pooled view:
    every seed's reaches together (each target row names its seed; the summary over the reachable ones)."""
    folder = pathlib.Path(folder)
    config = reach_experiment.config_of(folder)
    if not getattr(config, "seeds", ()):
        return reach_experiment.reach_targets(folder, targets, steps, combination)
    per_seed = []
    for seed in config.seeds:
        if not (seed_folder(folder, seed) / runfolder.CONFIG_AS_RUN).exists():
            raise runfolder.RunError(f"{folder}: seed {seed} has not started (no {SEEDS_DIR}/seed{seed}); run it "
                                  "with --resume first")
        result = reach_experiment.reach_targets(seed_folder(folder, seed), targets, steps, combination)
        per_seed.append({"seed": seed, "targets": result["targets"], "summary": result["summary"]})
    pooled = [{**row, "seed": entry["seed"]} for entry in per_seed for row in entry["targets"]]
    summary = {**reach_metrics.summarise([row for row in pooled if row["reachable"]]),
               "n_unreachable": sum(not row["reachable"] for row in pooled)}
    return {**{k: v for k, v in result.items() if k not in ("targets", "summary")}, "run": str(folder),
            "seeds": list(config.seeds), "targets": pooled, "summary": summary, "per_seed": per_seed}

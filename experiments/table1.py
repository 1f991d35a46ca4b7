"""Table I of the paper (section III.E): population size against generation of the first peak fitness,
maximum fitness and average hidden nodes, over many seeds, as one batched run (`jaxneat.batch.NEATBatch`).

The paper ran each of the sizes 50, 100, 150, 200, 300 and 500 once for 150 generations on 10 targets
(inputs the target (x, y), outputs the nine muscle activations that hold the hand there), so its table is one
sample per size. Here every size runs with `seeds` seeds, all sizes x seeds advancing together (one
evaluation call per generation), and each quantity is reported as the mean over seeds with its 95 %
confidence interval (Student t, `mean_ci`).

Definitions (per run; the paper does not define them):
- first peak generation: the first generation whose champion fitness is within `peak_tolerance` of the run's
  maximum over all generations (generations counted from 0);
- max fitness: the largest champion fitness of any generation; the fitness is
  `experiments.tasks`' regression fitness 1 / (1 + sqrt(mse / target variance)) (predicting the mean scores
  0.5, a perfect fit 1), not the paper's (which it does not give), so the paper's values are beside ours
  for their trend, not for a level-by-level comparison;
- average hidden nodes: the mean number of hidden nodes over the population of the last generation (the best
  genome's count is reported too).

Network units of the Position-Activation set (`experiments.datasets.position_activation`): inputs are the
target (x, y) mapped to [-1, 1] over the set's bounding box; outputs the activations divided by the set's
largest activation. The NEAT settings default to the project's regression settings (`tasks.PA_NEAT_OVERRIDES`
on the "paper" preset: tanh hidden nodes, clamped outputs), with `pop_size` from `sizes`.

Run folder (kind "table1"):

    datasets/position_activation.npz, .json   the training set
    checkpoints/latest.json, checkpoints/genNNNN/runRRR.npz   every run's NEAT state, every few generations
    shares/processI/             divided among processes (`experiments.shares`): process I's runs I, I + N, ...
                                 (its checkpoints/ as above, log.txt, done.json with its runs' history);
                                 process 0 merges them into history.json
    history.json                 per run: champion fitness, mean fitness, hidden nodes per generation
    table1.md                    the table, with the paper's values beside ours
    figures/best_fitness.png, figures/hidden_nodes.png   mean over seeds with 95 % bands, per size
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
import shlex
import shutil
import time

import jax
import jax.numpy as jnp
import numpy as np
from matplotlib.figure import Figure

from experiments import datasets, tasks
from experiments.datasets import PositionActivationSetConfig
from experiments.figures import save_png
from experiments.runfolder import (
    METRICS, Budget, RunError, RunFolder, Stopped, check_same_config, load_metrics, read_json, write_json,
)
from experiments.schema import ConfigError, ExperimentConfig, join, neat_config, neat_table, option
from experiments.shares import DONE_FILE, SHARES_DIR, Share, done, mark_done, poll, wait_for_shares
from experiments.stats import mean_ci
from experiments.training import arm_params
from jaxneat import NEAT, load_checkpoint, save_checkpoint
from jaxneat.batch import NEATBatch
from jaxneat.genome_io import write_atomically
from jaxneat.network import forward_population

# Table I of the paper: population size -> (generation of the first peak, max fitness, average hidden nodes).
PAPER_TABLE1 = {50: (23, 0.838, 4.22), 100: (47, 0.860, 5.27), 150: (69, 0.838, 4.78),
                200: (30, 0.846, 5.66), 300: (92, 0.867, 6.71), 500: (117, 0.870, 10.27)}
QUANTITIES = ("first_peak_generation", "max_fitness", "mean_hidden_nodes")
NUM_INPUTS, NUM_OUTPUTS = 2, 9


# ---------------------------------------------------------------------------------------------------------
# Config (kind "table1")
# ---------------------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Table1FiguresConfig:
    enabled: bool = option(True, "draw the figures (PNG)")


_TABLE1_NEAT = {k: v for k, v in neat_table(0, tasks.PA_NEAT_OVERRIDES).items() if k != "pop_size"}


@dataclasses.dataclass(frozen=True)
class Table1Config(ExperimentConfig):
    experiment: str = option("table1", "experiment kind")
    seed: int = option(0, "NEAT seed of the first run of every size (the others: seed + 1, seed + 2, ...); "
                       "--seed sets it", low=0)
    sizes: tuple[int, ...] = option([50, 100, 150, 200, 300, 500], "population sizes (the paper's six)", low=2)
    seeds: int = option(10, "runs per size", low=1)
    generations: int = option(150, "generations of every run (the paper's 150)", low=1)
    peak_tolerance: float = option(0.001, "first peak: the first generation within this of the run's maximum "
                                   "fitness", low=0.0)
    dataset: PositionActivationSetConfig = option(PositionActivationSetConfig(), "the Position-Activation set")
    neat: dict = option(_TABLE1_NEAT, "jaxneat.NEATConfig options of every run (pop_size comes from sizes): "
                        "the keys given override these, which override the preset")
    figures: Table1FiguresConfig = option(Table1FiguresConfig(), "figures")

    def check(self, path):
        if not self.sizes or len(set(self.sizes)) != len(self.sizes):
            raise ConfigError(f"{join(path, 'sizes')}: must be distinct population sizes, got {list(self.sizes)}")
        if "pop_size" in self.neat:
            raise ConfigError(f"{join(path, 'neat.pop_size')}: set by sizes, not here")
        self.neat_config(self.sizes[0], path)

    def neat_config(self, size: int, path: str = ""):
        return neat_config({**self.neat, "pop_size": size}, NUM_INPUTS, NUM_OUTPUTS, join(path, "neat"))


# ---------------------------------------------------------------------------------------------------------
# The task
# ---------------------------------------------------------------------------------------------------------


class PositionActivationTask:
    """Regression fitness on the Position-Activation set: `outputs(nets)` on the device (traceable, the
    networks' outputs on every target), `score(outputs)` on the host (float64), as `NEATBatch.step` takes
    them. fitness = 1 / (1 + sqrt(mse / reference_mse)), reference_mse the targets' variance (module
    docstring); a non-finite output gives a NaN fitness, which `NEAT.tell` counts and treats as worst."""

    def __init__(self, dataset):
        targets = np.asarray(dataset.targets, np.float64)
        low, high = dataset.inputs.min(axis=0), dataset.inputs.max(axis=0)
        half = np.where(high > low, (high - low) / 2, 1.0)
        self.inputs = jnp.asarray((dataset.inputs - (high + low) / 2) / half, jnp.float32)
        self.targets = targets / targets.max()
        self.reference_mse = float(np.mean(np.square(self.targets - self.targets.mean(axis=0))))
        if not self.reference_mse > 0:
            raise ValueError("the Position-Activation set has constant targets: nothing to learn")

    def outputs(self, nets):
        return forward_population(nets, self.inputs)

    def score(self, outputs) -> np.ndarray:
        error = np.square(np.asarray(outputs, np.float64) - self.targets).reshape(len(outputs), -1)
        return 1.0 / (1.0 + np.sqrt(error.mean(axis=1) / self.reference_mse))


def run_summary(history: list[dict], peak_tolerance: float) -> dict:
    """Table I's quantities of one run from its per-generation rows (module docstring)."""
    best = np.array([row["best_fitness"] for row in history], np.float64)
    best = np.where(np.isfinite(best), best, -np.inf)
    peak = float(best.max())
    return {"first_peak_generation": int(np.flatnonzero(best >= peak - peak_tolerance)[0]), "max_fitness": peak,
            "mean_hidden_nodes": float(history[-1]["mean_hidden_nodes"]),
            "best_hidden_nodes": int(history[-1]["best_hidden_nodes"])}


def size_rows(summaries: dict) -> list[dict]:
    """{size: [run summary, ...]} -> per size: every quantity's mean and 95 % CI over seeds, the paper's."""
    rows = []
    for size, runs in summaries.items():
        row = {"size": int(size), "seeds": len(runs)}
        for name in (*QUANTITIES, "best_hidden_nodes"):
            stats = mean_ci([run[name] for run in runs])
            row[name] = {"mean": float(stats["mean"]), "ci95": float(stats["ci"]),
                         "values": [run[name] for run in runs]}
        paper = PAPER_TABLE1.get(int(size))
        row["paper"] = None if paper is None else dict(zip(QUANTITIES, paper))
        rows.append(row)
    return rows


def table_markdown(rows: list[dict], generations: int, peak_tolerance: float) -> str:
    """Table I as Markdown: ours (mean ± 95 % CI over seeds) beside the paper's single runs."""
    def ours(row, name, digits):
        s = row[name]
        ci = "n/a" if not math.isfinite(s["ci95"]) else f"{s['ci95']:.{digits}f}"
        return f"{s['mean']:.{digits}f} ± {ci}"

    def paper(row, name, digits):
        return "–" if row["paper"] is None else f"{row['paper'][name]:.{digits}f}"

    lines = [
        f"# Table I: population size ({generations} generations, Position-Activation set)",
        "",
        "Ours: mean ± 95 % confidence interval (Student t) over the seeds; paper: its single run per size.",
        "",
        "| population | seeds | first peak generation | paper | max fitness | paper | average hidden nodes | paper "
        "| best genome's hidden nodes |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for row in rows:
        lines.append(f"| {row['size']} | {row['seeds']} | {ours(row, 'first_peak_generation', 1)} | "
                     f"{paper(row, 'first_peak_generation', 0)} | {ours(row, 'max_fitness', 3)} | "
                     f"{paper(row, 'max_fitness', 3)} | {ours(row, 'mean_hidden_nodes', 2)} | "
                     f"{paper(row, 'mean_hidden_nodes', 2)} | {ours(row, 'best_hidden_nodes', 2)} |")
    lines += [
        "",
        f"First peak generation: the first generation (from 0) whose champion is within {peak_tolerance:g} of the "
        "run's maximum. Max fitness: the best champion of any generation; our fitness is 1 / (1 + sqrt(mse / "
        "target variance)), not the paper's (undefined there), so compare trends, not levels. Average hidden "
        "nodes: the mean over the last generation's population.",
        "",
    ]
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------------------
# The run (kind "table1")
# ---------------------------------------------------------------------------------------------------------


def run_plan(config) -> list[tuple[int, int]]:
    """(population size, NEAT seed) of every run, size-major."""
    return [(size, config.seed + k) for size in config.sizes for k in range(config.seeds)]


def _history_rows(state) -> list[dict]:
    keep = ("generation", "best_fitness", "mean_fitness", "mean_hidden_nodes", "best_hidden_nodes",
            "num_species", "nonfinite_fitness")
    return [{k: row[k] for k in keep} for row in state.history]


def _progress_line(generation: int, generations: int, plan, infos, timing) -> str:
    parts = [f"[table1] gen {generation:3d}/{generations}"]
    sizes = list(dict.fromkeys(size for size, _ in plan))
    for size in sizes:
        own = [info for (s, _), info in zip(plan, infos) if s == size]
        parts.append(f"{size}: best {np.mean([i['best_fitness'] for i in own]):.4f} "
                     f"hidden {np.mean([i['mean_hidden_nodes'] for i in own]):.2f}")
    parts.append(f"compile {1e3 * timing['compile_s']:.0f} ms, eval {1e3 * timing['eval_s']:.0f} ms, "
                 f"repro {1e3 * timing['reproduction_s']:.0f} ms")
    return " | ".join(parts)


def evolve_runs(rf, config, task, budget, runs: list[int]) -> tuple[list[dict], dict]:
    """The runs `runs` (indices into `run_plan`) for `generations` generations in one NEATBatch on this
    process's devices, checkpointed in `rf` every run.checkpoint_every generations (all runs' states, then
    checkpoints/latest.json naming them, so a kill never leaves a mixed set); resumes from the latest
    checkpoint. Returns (one history.json entry per run, timing)."""
    plan = run_plan(config)
    mine = [plan[r] for r in runs]
    neats = {size: NEAT(config.neat_config(size)) for size in config.sizes}
    batch = NEATBatch([neats[size] for size, _ in mine], devices=jax.local_devices())
    latest = rf.path / "checkpoints" / "latest.json"
    timing = {"compile_s": 0.0, "eval_s": 0.0, "reproduction_s": 0.0, "wall_s": 0.0}
    previous_wall = 0.0
    if latest.exists():
        saved = read_json(latest)
        states = tuple(load_checkpoint(rf.path / "checkpoints" / saved["folder"] / f"run{r:03d}.npz") for r in runs)
        timing = saved["timing"]
        previous_wall = timing["wall_s"]  # earlier sessions' evolution counts in the stage's wall time
        rf.say(f"[table1] resumed from checkpoints/{saved['folder']} at generation {states[0].generation}")
    else:
        states = batch.init([seed for _, seed in mine])
    rf.say(f"[table1] {len(mine)}{'' if len(mine) == len(plan) else f' of {len(plan)}'} runs "
           f"({len(config.sizes)} sizes x {config.seeds} seeds), {sum(size for size, _ in mine)} genomes per "
           f"generation, {len(batch.devices)} device(s)")

    def save(states) -> None:
        generation = states[0].generation
        folder = f"gen{generation:04d}"
        for r, state in zip(runs, states):
            save_checkpoint(rf.file("checkpoints", folder, f"run{r:03d}.npz"), state)
        previous = read_json(latest)["folder"] if latest.exists() else None
        write_json(latest, {"folder": folder, "generation": generation, "timing": timing})
        if previous and previous != folder:
            shutil.rmtree(rf.path / "checkpoints" / previous)

    saved_generation = states[0].generation
    step_keys = ("compile_s", "eval_s", "reproduction_s")
    try:
        while states[0].generation < config.generations:
            start = time.perf_counter()
            states, infos, _, step_timing = batch.step(states, task.outputs, task.score)
            step_timing["eval_s"] += step_timing["gather_s"]  # one process: the transfer to the host
            for key in step_keys:
                timing[key] += step_timing[key]
            timing["wall_s"] += time.perf_counter() - start
            generation = states[0].generation
            best = [info["best_fitness"] for info in infos]
            rf.say(f"[table1] gen {generation - 1:3d}/{config.generations} | best fitness {min(best):.4f} to "
                   f"{max(best):.4f} over the {len(mine)} runs | eval {1e3 * step_timing['eval_s']:.0f} ms",
                   _progress_line(generation - 1, config.generations, mine, infos, step_timing))
            if generation == config.generations or generation % config.run.checkpoint_every == 0:
                save(states)
                saved_generation = generation
            budget.tick()
    except KeyboardInterrupt:  # Ctrl-C: keep the generations done (`states` is always a whole generation's)
        if states[0].generation > saved_generation:
            save(states)
        saved = f", saved in checkpoints/{read_json(latest)['folder']}" if latest.exists() else ""
        raise Stopped(f"in stage evolve at generation {states[0].generation}{saved}") from None
    entries = [{"size": size, "seed": seed, "best_genome_hidden_nodes": state.best_genome.num_hidden,
                "history": _history_rows(state)} for (size, seed), state in zip(mine, states)]
    return entries, {**{k: timing[k] for k in step_keys}, "previous_wall_s": previous_wall}


def evolve_share(folder, config, task, budget, share: Share, echo) -> tuple[list[dict], dict]:
    """This process's share of the runs in its own folder (`experiments.shares`), then its done-file; a
    share done before is read back. Returns what `evolve_runs` does."""
    finished = done(folder, share)
    if finished is None:
        sub = RunFolder(share.folder(folder), lambda line: echo(f"[process {share.index}] {line}"))
        runs = share.runs(len(run_plan(config)))
        entries, timing = evolve_runs(sub, config, task, budget, runs)
        mark_done(folder, share, {"runs": runs, "entries": entries, "timing": timing})
        return entries, timing
    echo(f"[table1] process {share.index}: share complete before ({SHARES_DIR}/process{share.index}), skipped")
    return finished["entries"], finished["timing"]


def evolve(rf, config, task, budget) -> dict:
    """Every run of the plan: in one process, or this process's share and then (process 0) the others'
    shares merged in plan order; writes history.json."""
    share = rf.share
    if share.count == 1:
        entries, timing = evolve_runs(rf, config, task, budget, list(range(len(run_plan(config)))))
    else:
        _, own = evolve_share(rf.path, config, task, budget, share, rf.say)
        resume = lambda i: shlex.join(["python", "-m", "experiments", "run", rf.metrics["source"], "--out",
                                       str(rf.path), "--num-processes", str(share.count), "--process-id", str(i),
                                       "--resume"])
        shares = wait_for_shares(rf.path, share.count, share.wait_s, rf.say, resume)
        by_run = {r: entry for found in shares for r, entry in zip(found["runs"], found["entries"])}
        entries = [by_run[r] for r in range(len(run_plan(config)))]
        # Device and host seconds summed over the processes; the stage's wall time is process 0's.
        timing = {k: sum(found["timing"][k] for found in shares) for k in ("compile_s", "eval_s", "reproduction_s")}
        timing.update(previous_wall_s=own["previous_wall_s"], processes=share.count)
    write_json(rf.file("history.json"), {"runs": entries})
    return {"generations": config.generations, "runs": len(entries), **timing}


def run_share(folder, config, share: Share, resume: bool, echo=print) -> None:
    """Process `share.index` > 0 of a table1 run divided among processes: waits for process 0 to create the
    run folder and its dataset, checks that it runs the same config, then evolves its share."""
    folder = pathlib.Path(folder)
    ready = lambda: True if (folder / METRICS).exists() and "datasets.position_activation" in load_metrics(
        folder)["stages"] else None
    if not ready():
        echo(f"[table1] process {share.index}: waiting for process 0's run folder and dataset in {folder}")
    if poll(ready, share.wait_s) is None:
        raise RunError(f"{folder}: process 0 did not create the run folder and its dataset within {share.wait_s:g} s "
                       "(start process 0 with the same command and --process-id 0)")
    check_same_config(folder, config, f"process {share.index}")
    if share.folder(folder).exists() and not resume:
        raise RunError(f"{share.folder(folder)} exists: pass --resume to continue this process's share")
    task = PositionActivationTask(datasets.Dataset.load(folder / "datasets" / "position_activation"))
    evolve_share(folder, config, task, Budget(None), share, echo)
    echo(f"[table1] process {share.index}: share complete ({share.folder(folder) / DONE_FILE})")


def summaries(history: dict, peak_tolerance: float) -> dict:
    """{size: [run summary, ...]} from history.json."""
    out: dict[int, list] = {}
    for run in history["runs"]:
        out.setdefault(run["size"], []).append(run_summary(run["history"], peak_tolerance))
    return out


def write_table(rf, config) -> dict:
    rows = size_rows(summaries(read_json(rf.path / "history.json"), config.peak_tolerance))
    text = table_markdown(rows, config.generations, config.peak_tolerance)
    write_atomically(rf.file("table1.md"), text.encode())
    evolve_stage = rf.metrics["stages"]["evolve"]
    rf.metrics["table1"] = {
        "sizes": list(config.sizes), "seeds": config.seeds, "generations": config.generations,
        "peak_tolerance": config.peak_tolerance, "rows": rows, "table": "table1.md",
        "timing": {k: evolve_stage[k] for k in ("compile_s", "eval_s", "reproduction_s")},
    }
    rf.say(text)
    return {}


def curves(history: dict, key: str) -> dict:
    """{size: (runs, generations) array of `key`}."""
    out: dict[int, list] = {}
    for run in history["runs"]:
        out.setdefault(run["size"], []).append([row[key] for row in run["history"]])
    return {size: np.asarray(values, np.float64) for size, values in out.items()}


def draw_figures(rf, config) -> dict:
    history = read_json(rf.path / "history.json")
    paths = []
    for key, label, name in (("best_fitness", "best fitness (champion)", "best_fitness"),
                             ("mean_hidden_nodes", "hidden nodes (population mean)", "hidden_nodes")):
        figure = Figure(figsize=(7, 4.5))
        ax = figure.add_subplot()
        for size, values in curves(history, key).items():
            stats = mean_ci(values)
            generation = np.arange(values.shape[1])
            line, = ax.plot(generation, stats["mean"], label=f"{size}")
            if values.shape[0] > 1:
                ax.fill_between(generation, stats["mean"] - stats["ci"], stats["mean"] + stats["ci"],
                                color=line.get_color(), alpha=0.2, linewidth=0)
        ax.set_xlabel("generation")
        ax.set_ylabel(label)
        ax.set_title(f"{label}: mean over {config.seeds} seeds, 95 % band")
        ax.legend(title="population", fontsize=8)
        ax.grid(alpha=0.3)
        paths.append(save_png(figure, rf.path / "figures" / f"{name}.png"))
    rf.metrics["figures"] = [rf.relative(path) for path in paths]
    return {}


def run_table1(rf, config, budget) -> None:
    """The "table1" experiment: dataset, batched evolution, table, figures (module docstring)."""
    def build():
        dataset = datasets.position_activation(arm_params(config), **dataclasses.asdict(config.dataset))
        npz, _ = dataset.save(rf.file("datasets", "position_activation"))
        rf.metrics["datasets"] = {"position_activation": {"num_samples": dataset.size, "path": rf.relative(npz)}}
        return {}

    rf.stage("datasets.position_activation", build)
    task = PositionActivationTask(datasets.Dataset.load(rf.path / "datasets" / "position_activation"))
    rf.stage("evolve", lambda: evolve(rf, config, task, budget))
    rf.stage("table", lambda: write_table(rf, config))
    if config.figures.enabled:
        rf.stage("figures", lambda: draw_figures(rf, config))
    for path in rf.metrics.get("figures", []):
        rf.say(str(rf.path / path))

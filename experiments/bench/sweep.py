"""The batched Table I sweep (`jaxneat.batch.NEATBatch`: all runs, one evaluation call per generation) against
the same runs one after another (`NEAT` alone, each with its own compile and evaluation call per generation),
on the same machine, printed as a ratio.

Both sides evolve the same (size, seed) runs on the Position-Activation set with the table1 settings
(`experiments.table1`) and end in the same states. Every measurement runs in a fresh Python process, so each
side pays its own XLA compilations as a user would (the sequential side compiles per population size and
capacity, the batched one per capacity of the combined population); the sides alternate, and the table
gives the median over the repeats of the wall time of the evolution (dataset building excluded) and its
split into host compile, evaluation (device call and scoring; the calls that compiled apart from the steady
ones) and reproduction. On a CPU the steady evaluation costs about the same per genome on both sides: what
batching saves there is the XLA compiles (once per capacity instead of once per population size) and the
per-call overhead of small populations, while host compile and reproduction stay per run.

    python -m experiments.bench.sweep                                  # 6 sizes x 3 seeds x 30 generations
    python -m experiments.bench.sweep --seeds 10 --generations 150 --repeats 1   # the whole table1 config
"""

from __future__ import annotations

import argparse
import json
import pathlib
import subprocess
import sys
import tempfile
import time

import jax
import numpy as np

from experiments import datasets, table1
from experiments.training import arm_params
from jaxneat import NEAT
from jaxneat.batch import NEATBatch


def measure(mode: str, dataset_path: str, sizes, seeds: int, generations: int) -> dict:
    """Seconds of one side: {"wall_s", "compile_s", "eval_s", "xla_eval_s", "reproduction_s", "final_best"};
    "xla_eval_s" is the part of "eval_s" in the calls that traced the device function (XLA compiles: a
    trace counter inside it), so "eval_s" minus it is the steady-state evaluation."""
    config = table1.Table1Config(sizes=tuple(sizes), seeds=seeds, generations=generations)
    task = table1.PositionActivationTask(datasets.Dataset.load(dataset_path))
    plan = table1.run_plan(config)
    neats = {size: NEAT(config.neat_config(size)) for size in config.sizes}
    totals = {"compile_s": 0.0, "eval_s": 0.0, "xla_eval_s": 0.0, "reproduction_s": 0.0}
    traces = [0]

    def outputs(nets):
        traces[0] += 1
        return task.outputs(nets)

    start = time.perf_counter()
    if mode == "batched":
        batch = NEATBatch([neats[size] for size, _ in plan])
        states = batch.init([seed for _, seed in plan])
        for _ in range(generations):
            traced = traces[0]
            states, _, _, timing = batch.step(states, outputs, task.score)
            for key in ("compile_s", "eval_s", "reproduction_s"):
                totals[key] += timing[key]
            totals["xla_eval_s"] += timing["eval_s"] if traces[0] > traced else 0.0
    else:
        evaluate = jax.jit(outputs)
        states = []
        for size, seed in plan:
            neat = neats[size]
            state = neat.init(seed)
            for _ in range(generations):
                begin = time.perf_counter()
                nets = neat.networks(state)
                compiled = time.perf_counter()
                traced = traces[0]
                fitness = task.score(np.asarray(evaluate(nets)))
                evaluated = time.perf_counter()
                state, _ = neat.tell(state, fitness)
                totals["compile_s"] += compiled - begin
                totals["eval_s"] += evaluated - compiled
                totals["xla_eval_s"] += evaluated - compiled if traces[0] > traced else 0.0
                totals["reproduction_s"] += time.perf_counter() - evaluated
            states.append(state)
    return {"wall_s": time.perf_counter() - start, **totals,
            "final_best": [s.history[-1]["best_fitness"] for s in states]}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="50,100,150,200,300,500", help="population sizes, comma-separated")
    parser.add_argument("--seeds", type=int, default=3, help="runs per size")
    parser.add_argument("--generations", type=int, default=30)
    parser.add_argument("--repeats", type=int, default=3, help="fresh-process measurements of each side")
    parser.add_argument("--measure", choices=("batched", "sequential"), help=argparse.SUPPRESS)
    parser.add_argument("--dataset", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    sizes = [int(s) for s in args.sizes.split(",")]
    if args.measure:  # a child process: one measurement, as JSON on the last line
        print(json.dumps(measure(args.measure, args.dataset, sizes, args.seeds, args.generations)))
        return 0
    with tempfile.TemporaryDirectory() as folder:
        path = pathlib.Path(folder) / "position_activation"
        datasets.position_activation(arm_params(table1.Table1Config())).save(path)
        results = {"batched": [], "sequential": []}
        for repeat in range(args.repeats):
            for mode in ("sequential", "batched") if repeat % 2 else ("batched", "sequential"):
                done = subprocess.run([sys.executable, "-m", "experiments.bench.sweep", "--measure", mode,
                                       "--dataset", str(path), "--sizes", args.sizes, "--seeds", str(args.seeds),
                                       "--generations", str(args.generations)],
                                      capture_output=True, text=True, check=True)
                results[mode].append(json.loads(done.stdout.strip().splitlines()[-1]))
                print(f"repeat {repeat + 1} {mode:10s} {results[mode][-1]['wall_s']:7.1f} s", flush=True)
    if results["batched"][0]["final_best"] != results["sequential"][0]["final_best"]:
        raise AssertionError("the batched and sequential runs ended differently")
    runs = len(sizes) * args.seeds
    print(f"\n{runs} runs ({len(sizes)} sizes x {args.seeds} seeds) x {args.generations} generations, "
          f"{sum(sizes) * args.seeds} genomes per generation; median of {args.repeats} fresh processes each; "
          f"{len(jax.devices())} {jax.devices()[0].platform} device(s); both sides end in the same states")
    for rs in results.values():
        for r in rs:
            r["steady_eval_s"] = r["eval_s"] - r["xla_eval_s"]
    keys = ("wall_s", "compile_s", "eval_s", "xla_eval_s", "steady_eval_s", "reproduction_s")
    print(f"{'':12s} {'wall s':>8s} {'compile s':>10s} {'eval s':>8s} {'(XLA':>8s} {'steady)':>8s} {'repro s':>8s}")
    median = {mode: {k: float(np.median([r[k] for r in rs])) for k in keys} for mode, rs in results.items()}
    for mode in ("sequential", "batched"):
        print(f"{mode:12s} " + " ".join(f"{median[mode][k]:{w}.1f}" for k, w in zip(keys, (8, 10, 8, 8, 8, 8))))
    ratio = lambda key: median["sequential"][key] / max(median["batched"][key], 1e-9)
    print(f"{'ratio':12s} " + " ".join(f"{ratio(k):{w - 1}.2f}x" for k, w in zip(keys, (8, 10, 8, 8, 8, 8)))
          + "   (sequential / batched)")
    print("eval s: device calls and scoring; (XLA: the calls that compiled, steady: the others); host compile "
          "and reproduction are NumPy, per run on both sides")
    return 0


if __name__ == "__main__":
    sys.exit(main())

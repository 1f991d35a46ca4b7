"""One population across processes: 1 process against N local processes (one CPU core and one device each,
jax.distributed over gloo) evolving one Angle-Activation population on the closed-loop arm fitness, with
every generation split into its parts.

Each configuration runs in fresh processes (``--worker``), pinned to cores 0 .. N-1; after ``--warmup``
generations (compiles) it times ``--generations`` generations of ``NEATBatch.step``:

- host compile: ``compile_networks`` of this process's shards (divided among the processes);
- device: the closed loop (the working design's DLS Position-Angle stage and a NEAT Angle-Activation
  network on ``--reaches`` reaches of ``--steps`` control steps), the shard of every process in parallel;
- gather: the per-genome costs to every process (an all-gather across processes; one transfer alone);
- reproduction: ``NEAT.tell`` (replicated: every process runs all of it, so it is not divided);
- agree: the state hash and its all-gather (``jaxneat.distributed.check_agreement``);
- broadcast (not part of the step): what the other design would send instead of replicating the host, the
  next population's arrays broadcast from process 0 (``multihost_utils.broadcast_one_to_all``).

The host fraction printed is (reproduction + agree) / generation of the 1-process run: the part that more
processes do not divide (docs/distributed.md turns it into expected speed-ups).

``--sweep`` times a small table1 sweep instead (``--sweep-set`` overrides of the shipped table1 config),
through the command line, in 1 process and divided among N (``--num-processes N --process-id I``): the
whole wall time, the evolve stage, and the rest (start-up, dataset, merge, table, figures), which more
processes do not divide.

    python -m experiments.bench.distributed
    python -m experiments.bench.distributed --pop 512 --processes 1 2 --generations 3
    python -m experiments.bench.distributed --sweep
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import jax
import jaxarm
import numpy as np
from jax.experimental import multihost_utils

from experiments import control, datasets, features, reference, tasks
from jaxneat import NEAT
from jaxneat.batch import NEATBatch
from jaxneat.distributed import free_port, initialize

PARTS = ("compile_s", "eval_s", "gather_s", "reproduction_s", "agree_s", "broadcast_s")
SERIAL = ("reproduction_s", "agree_s")


def parse(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--processes", type=int, nargs="+", default=[1, 2], help="process counts to compare")
    parser.add_argument("--pop", type=int, default=256, help="population size")
    parser.add_argument("--reaches", type=int, default=8, help="reaches per genome")
    parser.add_argument("--steps", type=int, default=10, help="control steps (50 ms) per reach")
    parser.add_argument("--warmup", type=int, default=2, help="untimed generations first (compiles)")
    parser.add_argument("--generations", type=int, default=3, help="timed generations")
    parser.add_argument("--sweep", action="store_true", help="time a table1 sweep instead")
    parser.add_argument("--sweep-set", nargs="+", default=["sizes=[50, 100]", "seeds=4", "generations=30"],
                        metavar="KEY=VALUE", help="overrides of the table1 config for --sweep")
    parser.add_argument("--worker", nargs=3, metavar=("COORDINATOR", "NUM_PROCESSES", "PROCESS_ID"),
                        help=argparse.SUPPRESS)
    parser.add_argument("--result", help=argparse.SUPPRESS)
    return parser.parse_args(argv)


def closed_loop(args):
    """(NEAT, device_fn, score_fn): the closed-loop fitness of an Angle-Activation population."""
    p = jaxarm.default_params()
    aa_features = features.AngleActivationFeatures.for_arm(p)
    reaches = datasets.closed_loop_reaches(p, n_long=args.reaches // 2, n_short=args.reaches - args.reaches // 2,
                                           seed=0)
    task = tasks.ClosedLoopTask.from_dataset(p, reference.dls_policy(p), aa_features, reaches, steps=args.steps,
                                             hold_steps=min(5, args.steps))

    def device_fn(nets):  # per-genome, per-reach cost (P, R)
        traj = control.run_reaches_population(p, task.position_angle, control.network_policy(nets, aa_features, p),
                                              task.start_state, task.targets, task.steps, task.epsilon_m)
        return tasks.closed_loop_cost(traj.error_m, task.hold_steps, task.tolerance_m, task.cap_m)[0]

    def score_fn(cost):
        return 1.0 / (1.0 + np.asarray(cost, np.float64).mean(axis=1))

    return NEAT(tasks.aa_neat_config(aa_features, pop_size=args.pop)), device_fn, score_fn


def worker(args) -> None:
    coordinator, num_processes, process_id = args.worker[0], int(args.worker[1]), int(args.worker[2])
    if num_processes > 1:
        initialize(coordinator, num_processes, process_id)
    neat, device_fn, score_fn = closed_loop(args)
    batch = NEATBatch([neat])
    states = batch.init([0])
    rows = []
    for generation in range(args.warmup + args.generations):
        states, _, _, timing = batch.step(states, device_fn, score_fn)
        start = time.perf_counter()
        if batch.multiprocess:
            jax.block_until_ready(multihost_utils.broadcast_one_to_all(states[0].population.arrays()))
        timing["broadcast_s"] = time.perf_counter() - start if batch.multiprocess else 0.0
        if generation >= args.warmup:
            rows.append(timing)
    if process_id == 0:
        mean = {part: float(np.mean([row[part] for row in rows])) for part in PARTS}
        mean["population_bytes"] = sum(a.nbytes for a in states[0].population.arrays().values())
        with open(args.result, "w") as f:
            json.dump(mean, f)


def launch(args, num_processes: int, result: str) -> None:
    """N worker processes, process i pinned to core i with one XLA host device."""
    coordinator = f"127.0.0.1:{free_port()}"
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=1"}
    common = ["--pop", str(args.pop), "--reaches", str(args.reaches), "--steps", str(args.steps),
              "--warmup", str(args.warmup), "--generations", str(args.generations), "--result", result]
    processes, logs = [], []
    for i in range(num_processes):
        argv = [sys.executable, "-m", "experiments.bench.distributed", "--worker", coordinator,
                str(num_processes), str(i), *common]
        logs.append(tempfile.TemporaryFile("w+"))  # gloo's connection lines; a failure's traceback
        processes.append(subprocess.Popen(argv, env=env, stdout=logs[-1], stderr=subprocess.STDOUT,
                                          preexec_fn=lambda i=i: os.sched_setaffinity(0, {i})))
    for process, log in zip(processes, logs):
        if process.wait():
            log.seek(0)
            raise SystemExit(f"distributed bench: a worker failed (exit code {process.returncode}):\n{log.read()}")


def sweep(args) -> None:
    """The table1 sweep in 1 process and divided among N, through the command line."""
    overrides = [part for assignment in args.sweep_set for part in ("--set", assignment)]
    print(f"table1 sweep ({', '.join(args.sweep_set)}), through `python -m experiments run table1`")
    print("\n| processes | wall s | evolve stage s | rest s | speed-up | load (1 min) before/after |")
    print("|---|---|---|---|---|---|")
    base = None
    for n in args.processes:
        with tempfile.TemporaryDirectory() as tmp:
            load, start = os.getloadavg()[0], time.perf_counter()
            processes, logs = [], []
            for i in range(n):
                flags = [] if n == 1 else ["--num-processes", str(n), "--process-id", str(i)]
                logs.append(tempfile.TemporaryFile("w+"))
                processes.append(subprocess.Popen(
                    [sys.executable, "-m", "experiments", "run", "table1", "--out", f"{tmp}/run", *overrides,
                     *flags], stdout=logs[-1], stderr=subprocess.STDOUT,
                    preexec_fn=lambda i=i: os.sched_setaffinity(0, {i})))
            for process, log in zip(processes, logs):
                if process.wait():
                    log.seek(0)
                    raise SystemExit(f"distributed bench: a sweep process failed:\n{log.read()}")
            wall = time.perf_counter() - start
            with open(f"{tmp}/run/metrics.json") as f:
                evolve = json.load(f)["stages"]["evolve"]["wall_s"]
        base = base or wall
        print(f"| {n} | {wall:.1f} | {evolve:.1f} | {wall - evolve:.1f} | {base / wall:.2f}x | "
              f"{load:.2f} / {os.getloadavg()[0]:.2f} |")


def main(argv=None) -> None:
    args = parse(argv)
    if args.worker:
        return worker(args)
    cores = os.cpu_count() or 1
    if max(args.processes) > cores:
        raise SystemExit(f"--processes: at most {cores} (one core each on this machine)")
    if args.sweep:
        return sweep(args)
    print(f"closed-loop fitness, population {args.pop}, {args.reaches} reaches x {args.steps} control steps; "
          f"{args.generations} timed generations after {args.warmup}; jax {jax.__version__}")
    results = {}
    for n in args.processes:
        load = os.getloadavg()[0]
        result = f"/tmp/jaxneat-bench-distributed-{os.getpid()}-{n}.json"
        launch(args, n, result)
        with open(result) as f:
            results[n] = json.load(f) | {"load_before": load, "load_after": os.getloadavg()[0]}
        os.remove(result)
    print("\n| processes | generation ms | host compile | device | gather | reproduction | agree | speed-up "
          "| broadcast instead | load (1 min) before/after |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    total = lambda r: sum(r[part] for part in PARTS if part != "broadcast_s")
    base = total(results[min(results)])
    for n, r in results.items():
        ms = lambda part: f"{1e3 * r[part]:.1f}"
        print(f"| {n} | {1e3 * total(r):.0f} | {ms('compile_s')} | {ms('eval_s')} | {ms('gather_s')} | "
              f"{ms('reproduction_s')} | {ms('agree_s')} | {base / total(r):.2f}x | {ms('broadcast_s')} "
              f"({r['population_bytes'] / 1e6:.2f} MB) | {r['load_before']:.2f} / {r['load_after']:.2f} |")
    one = results[min(results)]
    serial = sum(one[part] for part in SERIAL) / total(one)
    print(f"\nhost fraction not divided by processes ({' + '.join(SERIAL)}) at {min(results)} process(es): "
          f"{100 * serial:.2f} % (machine shared with other work: see the load)")


if __name__ == "__main__":
    main()

"""Double pole balancing, the NEAT paper's benchmark (Stanley & Miikkulainen 2002, section 5), with jaxneat.

- ``--velocities yes`` (Markovian): six inputs (x, x_dot, theta1, theta1_dot, theta2, theta2_dot, scaled as in
  the NEAT reference code), population 150, ``paper`` preset with weight steps of up to +-0.5; fitness =
  decisions balanced from the standard start (long pole at 0.07 rad); solved when a genome balances 100,000
  decisions. The NEAT paper: 3,600 evaluations on average.
- ``--velocities no`` (non-Markovian): three inputs (x, theta1, theta2), population 1,000, c3 = 3.0 and
  delta_t = 4.0 (NEAT paper), weight steps of up to +-0.5, recurrent networks; fitness = the damping fitness
  of Gruau et al. (1996) over 1,000 decisions. Each generation the best genome not tested before must
  balance 100,000 decisions and then 1,000 decisions from at least 200 of the 625 generalisation start
  states. The NEAT paper: 33,184 evaluations, generalisation 286 on average. The networks are jaxneat's
  recurrent networks with state (``jaxneat.recurrent_state`` / ``recurrent_step``).

Evaluations are counted as the NEAT reference code does: population x (generations before the solving one)
+ the winner's position in the solving generation (1-based). A run that does not solve within
``--generations`` is a failure (excluded from the means, counted in ``failures``). Generalisation is measured
for every winner (for the Markovian task too, where the paper does not report it). Every generation's whole
population is balanced in one jitted call (``experiments.envs.pole_balancing.run_episodes``).

    python -m experiments.bench.double_pole --velocities yes --runs 5 --seed 0 --json /tmp/pole.json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import jax
import numpy as np

import jaxneat
from experiments.bench.xor import parse_overrides
from experiments.envs import double_pole, pole_balancing as pb
from jaxneat import NEAT, NEATConfig
from jaxneat.genome_io import write_atomically

PAPER_MEAN_EVALUATIONS = {True: 3_600, False: 33_184}  # Stanley & Miikkulainen (2002), section 5
GENERALIZATION_TO_SOLVE = 200


@dataclasses.dataclass(frozen=True)
class Task:
    velocities: bool
    controller: pb.Controller  # the whole compiled population
    single_controller: pb.Controller  # any slice of it (candidates)
    neat_overrides: dict
    action_mode: str = "continuous"
    env: double_pole.DoublePoleParams = double_pole.DoublePoleParams()

    @property
    def num_inputs(self) -> int:
        return 6 if self.velocities else 3


# The size of a weight perturbation, which the NEAT paper does not give: the preset's uniform steps of up to
# +-3.5 (tuned on XOR) make nearly every child of a balancing controller a new random one; steps of up to
# +-0.5 halved the evaluations on the tuning seeds 200-219 of the task with velocities, and serve both tasks
# (docs/double_pole.md, "The weight step").
POLE_WEIGHT_MUTATE_POWER = 0.5


def markov_task(**kwargs) -> Task:
    """With velocities. NEAT paper, section 5: population 150, the ``paper`` preset; weight steps of up to
    +-POLE_WEIGHT_MUTATE_POWER."""
    return Task(True, pb.FEED_FORWARD, pb.FEED_FORWARD_EACH, {"weight_mutate_power": POLE_WEIGHT_MUTATE_POWER},
                **kwargs)


def non_markov_task(controller: pb.Controller | None = None, single_controller: pb.Controller | None = None,
                    feed_forward: bool = False, **kwargs) -> Task:
    """Without velocities. NEAT paper, section 5: population 1,000, add-link probability 0.3 (its setting for
    the larger population), c3 = 3.0, delta_t = 4.0; recurrent networks (default controllers: ``RECURRENT``);
    weight steps of up to +-POLE_WEIGHT_MUTATE_POWER."""
    overrides = dict(pop_size=1000, conn_add_prob=0.3, compatibility_weight_coefficient=3.0,
                     compatibility_threshold=4.0, feed_forward=feed_forward,
                     weight_mutate_power=POLE_WEIGHT_MUTATE_POWER)
    return Task(False, controller or RECURRENT, single_controller or RECURRENT, overrides, **kwargs)


def _take(nets, index):
    return jax.tree.map(lambda a: a[np.asarray(index)], nets)


def _genome_key(genome) -> bytes:
    fields = (genome.node_id, genome.node_kind, genome.node_activation, genome.node_bias, genome.node_response,
              genome.conn_in, genome.conn_out, genome.conn_weight, genome.conn_enabled)
    return b"".join(np.ascontiguousarray(a).tobytes() for a in fields)


def run_once(task: Task, seed: int, generations: int, config_overrides: dict | None = None,
             log=print) -> dict:
    """One evolutionary run; returns its JSON record."""
    start = time.perf_counter()
    config = NEATConfig.preset("paper", num_inputs=task.num_inputs, num_outputs=1,
                               **{**task.neat_overrides, **(config_overrides or {})})
    neat = NEAT(config)
    state, eval_s, tested = neat.init(seed), 0.0, set()
    starts = pb.standard_starts(task.env, config.pop_size)
    long_test = dict(max_steps=task.env.max_steps, velocities=task.velocities, action_mode=task.action_mode)
    record = dict(seed=seed, solved=False, generations=generations, evaluations=None, hidden_nodes=None,
                  enabled_connections=None, generalization=None, best_steps=0)
    for generation in range(1, generations + 1):
        t0 = time.perf_counter()
        nets = neat.networks(state)
        if task.velocities:
            steps = np.asarray(pb.run_episodes(task.env, task.controller, nets, starts, **long_test).steps[:, 0])
            fitness = steps.astype(np.float64)
            winners = np.flatnonzero(steps >= task.env.max_steps)
            candidate = int(winners[0]) if winners.size else None
        else:
            episodes = pb.run_episodes(task.env, task.controller, nets, starts, max_steps=pb.GRUAU_STEPS,
                                       velocities=False, track_damping=True, action_mode=task.action_mode)
            steps = np.asarray(episodes.steps[:, 0])
            fitness = np.asarray(pb.damping_fitness(episodes.steps[:, 0], episodes.damping[:, 0]), np.float64)
            candidate = None
            for index in np.argsort(-fitness, kind="stable"):  # the best genome not tested before
                key = _genome_key(state.population.genome(int(index)))
                if key not in tested:
                    tested.add(key)
                    long_steps = pb.run_episodes(task.env, task.single_controller, _take(nets, [index]),
                                                 starts[:1], **long_test).steps
                    candidate = int(index) if int(long_steps[0, 0]) >= task.env.max_steps else None
                    break
        generalization = None
        if candidate is not None:
            generalization = int(pb.generalization_scores(task.env, task.single_controller, _take(nets, [candidate]),
                                                          1, task.velocities, task.action_mode)[0])
            if not task.velocities and generalization < GENERALIZATION_TO_SOLVE:
                candidate = None
        eval_s += time.perf_counter() - t0
        record["best_steps"] = max(record["best_steps"], int(steps.max()))
        if candidate is not None:
            genome = state.population.genome(candidate)
            record.update(solved=True, generations=generation,
                          evaluations=config.pop_size * (generation - 1) + candidate + 1,
                          hidden_nodes=genome.num_hidden, enabled_connections=genome.num_enabled,
                          generalization=generalization)
            break
        state, _ = neat.tell(state, fitness)
    record.update(wall_s=round(time.perf_counter() - start, 3), eval_s=round(eval_s, 3))
    log(f"  seed {seed}: " + (f"solved in generation {record['generations']} ({record['evaluations']} "
                              f"evaluations), {record['hidden_nodes']} hidden, {record['enabled_connections']} "
                              f"enabled, generalisation {record['generalization']}" if record["solved"] else
                              f"not solved in {generations} generations (best {record['best_steps']} decisions)")
        + f", {record['wall_s']:.1f} s", flush=True)
    return record


def summarise(runs: list[dict]) -> dict:
    solved = [r for r in runs if r["solved"]]
    evaluations = [r["evaluations"] for r in solved]
    return {
        "runs": len(runs),
        "failures": len(runs) - len(solved),
        "mean_evaluations": float(np.mean(evaluations)) if solved else None,
        "median_evaluations": float(np.median(evaluations)) if solved else None,
        "mean_generalization": float(np.mean([r["generalization"] for r in solved])) if solved else None,
        "mean_generations": float(np.mean([r["generations"] for r in solved])) if solved else None,
        "mean_hidden_nodes": float(np.mean([r["hidden_nodes"] for r in solved])) if solved else None,
        "mean_enabled_connections": float(np.mean([r["enabled_connections"] for r in solved])) if solved else None,
        "wall_s": round(sum(r["wall_s"] for r in runs), 3),
    }


def format_table(title: str, velocities: bool, runs: list[dict], summary: dict) -> str:
    header = (f"{'seed':>5}{'solved':>7}{'gens':>6}{'evals':>8}{'hidden':>7}{'enabled':>8}{'general.':>9}"
              f"{'best steps':>11}{'eval s':>8}{'wall s':>8}")
    lines = [title, header, "-" * len(header)]
    for r in runs:
        def cell(key, width):
            return f"{'-' if r[key] is None else r[key]:>{width}}"
        lines.append(f"{r['seed']:>5}{'yes' if r['solved'] else 'no':>7}{r['generations']:>6}{cell('evaluations', 8)}"
                     f"{cell('hidden_nodes', 7)}{cell('enabled_connections', 8)}{cell('generalization', 9)}"
                     f"{r['best_steps']:>11}{r['eval_s']:>8.1f}{r['wall_s']:>8.1f}")

    def fmt(value, digits=1):
        return "-" if value is None else f"{value:.{digits}f}"
    lines.append(f"runs {summary['runs']}, failures {summary['failures']}; mean evaluations "
                 f"{fmt(summary['mean_evaluations'], 0)} (median {fmt(summary['median_evaluations'], 0)}; NEAT paper "
                 f"{PAPER_MEAN_EVALUATIONS[velocities]:,}), mean generations {fmt(summary['mean_generations'])}, "
                 f"mean generalisation {fmt(summary['mean_generalization'])}, hidden {fmt(summary['mean_hidden_nodes'], 2)}, "
                 f"enabled {fmt(summary['mean_enabled_connections'], 2)}, wall {summary['wall_s']:.1f} s")
    return "\n".join(lines)


def _fail(message: str):
    print(f"error: {message}", file=sys.stderr)
    raise SystemExit(2)


def _recurrent_init(nets, batch_shape):
    return jaxneat.recurrent_state(nets, batch_shape=batch_shape[1:])


def _recurrent_step(nets, memory, x):
    return jaxneat.recurrent_step(nets, memory, x)


# Recurrent networks with state (jaxneat.recurrent_state / recurrent_step: the same call for a whole
# population and for a slice of it).
RECURRENT = pb.Controller(_recurrent_init, _recurrent_step)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--velocities", required=True, help="yes (Markovian, 6 inputs) or no (3 inputs)")
    parser.add_argument("--runs", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0, help="first seed; run i uses seed + i")
    parser.add_argument("--generations", type=int, default=200, help="at most this many per run")
    parser.add_argument("--json", type=Path, default=None, help="write runs and summary to this file")
    parser.add_argument("--action", default="continuous", help=f"output-to-force mapping: {', '.join(pb.ACTION_MODES)}")
    parser.add_argument("--pop", type=int, default=None, help="population size (default: the task's)")
    parser.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                        help="jaxneat config overrides (ablations), e.g. --set compatibility_threshold=3.0")
    args = parser.parse_args(argv)
    if args.velocities not in ("yes", "no"):
        _fail(f"--velocities must be yes or no, got {args.velocities!r}")
    if args.runs < 1 or args.generations < 1:
        _fail(f"--runs and --generations must be >= 1, got {args.runs} and {args.generations}")
    if args.pop is not None and args.pop < 2:
        _fail(f"--pop must be >= 2, got {args.pop}")
    if args.action not in pb.ACTION_MODES:
        _fail(f"--action must be one of {', '.join(pb.ACTION_MODES)}, got {args.action!r}")
    if args.json is not None and not args.json.parent.is_dir():
        _fail(f"--json: folder {str(args.json.parent)!r} does not exist")
    if args.velocities == "yes":
        task = markov_task(action_mode=args.action)
    else:
        task = non_markov_task(action_mode=args.action)
    try:
        overrides = parse_overrides(args.set)
        if args.pop is not None:
            overrides["pop_size"] = args.pop
        config = NEATConfig.preset("paper", num_inputs=task.num_inputs, num_outputs=1,
                                   **{**task.neat_overrides, **overrides})
    except jaxneat.ConfigError as error:
        _fail(str(error))
    runs = [run_once(task, args.seed + i, args.generations, overrides) for i in range(args.runs)]
    summary = summarise(runs)
    print(format_table(f"double pole, velocities {args.velocities}, pop {config.pop_size}, action {task.action_mode}, "
                       f"at most {args.generations} generations", task.velocities, runs, summary))
    if args.json is not None:
        payload = {"task": {"velocities": task.velocities, "action_mode": task.action_mode,
                            "generations": args.generations, "first_seed": args.seed, "pop_size": config.pop_size,
                            "overrides": overrides},
                   "runs": runs, "summary": summary}
        write_atomically(args.json, (json.dumps(payload, indent=1) + "\n").encode())
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()

"""XOR: jaxneat (``paper`` preset) against neat-python 2.0.0 (its stock XOR example config), side by side.

Population 150, the same seeds for both libraries, at most 300 generations, under both solution criteria:

  (a) the NEAT paper's (Stanley & Miikkulainen 2002): fitness (4 - sum |output - target|)^2, solved when every
      output is on the right side of 0.5;
  (b) neat-python's stock example: fitness 4 - sum (output - target)^2, solved when the mean squared error is
      <= 0.025 (fitness >= 3.9).

Generations are counted the same way for both libraries: the number of evaluated generations up to and
including the first one that holds a solution (1 = the initial population). The winner is the best solving
genome of that generation; its hidden nodes and enabled connections are reported.

    python -m experiments.bench.xor                      # 100 seeds, both criteria, both libraries
    python -m experiments.bench.xor --runs 10 --criteria a --libraries jaxneat --set weight_mutate_power=1.0
    python -m experiments.bench.xor --first-seed 100 --runs 100 --criteria a --libraries jaxneat
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import os
import tempfile
import time

import jax
import jax.numpy as jnp
import numpy as np

from jaxneat import NEAT, NEATConfig, forward_population

XOR_X = np.array([[0, 0], [0, 1], [1, 0], [1, 1]], np.float64)
XOR_Y = np.array([0, 1, 1, 0], np.float64)
CRITERIA = {
    "a": "NEAT paper: fitness (4 - sum|o - t|)^2, solved when every output is on the right side of 0.5",
    "b": "neat-python: fitness 4 - sum (o - t)^2, solved when MSE <= 0.025",
}


def fitness_and_solved(outputs: np.ndarray, criterion: str) -> tuple[np.ndarray, np.ndarray]:
    """(P, 4) outputs -> (fitness (P,), solved (P,)) under criterion "a" or "b"."""
    outputs = np.asarray(outputs, np.float64)
    if criterion == "a":
        fitness = (4.0 - np.abs(outputs - XOR_Y).sum(axis=-1)) ** 2
        return fitness, np.all((outputs > 0.5) == (XOR_Y > 0.5), axis=-1)
    sse = ((outputs - XOR_Y) ** 2).sum(axis=-1)
    return 4.0 - sse, sse / 4.0 <= 0.025


@dataclasses.dataclass
class Outcome:
    generations: int | None  # None: not solved within the budget
    hidden: int = 0
    enabled: int = 0
    seconds: float = 0.0


@jax.jit
def _xor_outputs(nets):
    return forward_population(nets, jnp.asarray(XOR_X, jnp.float32))[..., 0]


def run_jaxneat(config: NEATConfig, seed: int, criterion: str, max_generations: int) -> Outcome:
    start = time.perf_counter()
    neat = NEAT(config)
    state = neat.init(seed)
    for generation in range(1, max_generations + 1):
        nets = neat.networks(state)
        fitness, solved = fitness_and_solved(np.asarray(_xor_outputs(nets)), criterion)
        if solved.any():
            winner = int(np.argmax(np.where(solved, fitness, -np.inf)))
            genome = state.population.genome(winner)
            return Outcome(generation, genome.num_hidden, genome.num_enabled, time.perf_counter() - start)
        state, _ = neat.tell(state, fitness)
    return Outcome(None, seconds=time.perf_counter() - start)


# neat-python's examples/xor/config-feedforward, plus the keys neat-python 2.0 requires to be explicit.
NEAT_PYTHON_XOR_CONFIG = """
[NEAT]
fitness_criterion     = max
fitness_threshold     = 1e9
pop_size              = {pop_size}
reset_on_extinction   = False
no_fitness_termination = False

[DefaultGenome]
activation_default      = sigmoid
activation_mutate_rate  = 0.0
activation_options      = sigmoid
aggregation_default     = sum
aggregation_mutate_rate = 0.0
aggregation_options     = sum
bias_init_mean          = 0.0
bias_init_stdev         = 1.0
bias_init_type          = gaussian
bias_max_value          = 30.0
bias_min_value          = -30.0
bias_mutate_power       = 0.5
bias_mutate_rate        = 0.7
bias_replace_rate       = 0.1
compatibility_disjoint_coefficient = 1.0
compatibility_weight_coefficient   = 0.5
conn_add_prob           = 0.5
conn_delete_prob        = 0.5
enabled_default         = True
enabled_mutate_rate     = 0.01
enabled_rate_to_true_add = 0.0
enabled_rate_to_false_add = 0.0
feed_forward            = True
initial_connection      = full
node_add_prob           = 0.2
node_delete_prob        = 0.2
num_hidden              = 0
num_inputs              = 2
num_outputs             = 1
response_init_mean      = 1.0
response_init_stdev     = 0.0
response_init_type      = gaussian
response_max_value      = 30.0
response_min_value      = -30.0
response_mutate_power   = 0.0
response_mutate_rate    = 0.0
response_replace_rate   = 0.0
single_structural_mutation = false
structural_mutation_surer = default
weight_init_mean        = 0.0
weight_init_stdev       = 1.0
weight_init_type        = gaussian
weight_max_value        = 30
weight_min_value        = -30
weight_mutate_power     = 0.5
weight_mutate_rate      = 0.8
weight_replace_rate     = 0.1

[DefaultSpeciesSet]
compatibility_threshold = 3.0

[DefaultStagnation]
species_fitness_func = max
max_stagnation       = 20
species_elitism      = 2

[DefaultReproduction]
elitism            = 2
survival_threshold = 0.2
min_species_size   = 1
"""


def neat_python_config(pop_size: int):
    import neat  # optional (the bench extra): imported only by the comparison that needs it

    with tempfile.NamedTemporaryFile("w", suffix=".ini", delete=False) as f:
        f.write(NEAT_PYTHON_XOR_CONFIG.format(pop_size=pop_size))
    try:
        return neat.Config(neat.DefaultGenome, neat.DefaultReproduction, neat.DefaultSpeciesSet,
                           neat.DefaultStagnation, f.name)
    finally:
        os.unlink(f.name)


def run_neat_python(config, seed: int, criterion: str, max_generations: int) -> Outcome:
    import neat  # optional (the bench extra): imported only by the comparison that needs it

    start = time.perf_counter()
    found = []

    def evaluate(genomes, cfg):
        outputs = np.array([[neat.nn.FeedForwardNetwork.create(g, cfg).activate(x)[0] for x in XOR_X]
                            for _, g in genomes])
        fitness, solved = fitness_and_solved(outputs, criterion)
        for (_, g), f in zip(genomes, fitness):
            g.fitness = float(f)
        if solved.any():
            found.append(genomes[int(np.argmax(np.where(solved, fitness, -np.inf)))][1])

    population = neat.Population(config, seed=seed)
    for generation in range(1, max_generations + 1):
        try:
            population.run(evaluate, 1)
        except neat.CompleteExtinctionException:
            break
        if found:
            g = found[0]
            hidden = sum(1 for key in g.nodes if key not in config.genome_config.output_keys)
            enabled = sum(1 for c in g.connections.values() if c.enabled)
            return Outcome(generation, hidden, enabled, time.perf_counter() - start)
    return Outcome(None, seconds=time.perf_counter() - start)


def summarise(outcomes: list[Outcome]) -> dict:
    solved = [o for o in outcomes if o.generations is not None]
    generations = np.array([o.generations for o in solved], float)
    return {
        "runs": len(outcomes),
        "failures": len(outcomes) - len(solved),
        "mean": generations.mean() if solved else float("nan"),
        "median": float(np.median(generations)) if solved else float("nan"),
        "worst": generations.max() if solved else float("nan"),
        "hidden": np.mean([o.hidden for o in solved]) if solved else float("nan"),
        "enabled": np.mean([o.enabled for o in solved]) if solved else float("nan"),
        "seconds": sum(o.seconds for o in outcomes),
    }


def print_table(criterion: str, results: dict[str, list[Outcome]], pop_size: int) -> None:
    print(f"\nXOR criterion ({criterion}): {CRITERIA[criterion]}; pop {pop_size}; generations counted 1 = initial")
    header = (f"{'library':<14}{'runs':>5}{'failures':>9}{'mean gen':>10}{'median':>8}{'worst':>7}"
              f"{'mean evals':>11}{'hidden':>8}{'enabled':>8}{'seconds':>9}")
    print(header)
    print("-" * len(header))
    for library, outcomes in results.items():
        s = summarise(outcomes)
        print(f"{library:<14}{s['runs']:>5}{s['failures']:>9}{s['mean']:>10.1f}{s['median']:>8.1f}"
              f"{s['worst']:>7.0f}{s['mean'] * pop_size:>11.0f}{s['hidden']:>8.2f}{s['enabled']:>8.2f}"
              f"{s['seconds']:>9.1f}", flush=True)


def parse_overrides(items: list[str]) -> dict:
    overrides = {}
    for item in items:
        key, _, value = item.partition("=")
        try:
            overrides[key] = ast.literal_eval(value)
        except (ValueError, SyntaxError):
            overrides[key] = value
    return overrides


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=100)
    parser.add_argument("--first-seed", type=int, default=0, help="seeds first-seed .. first-seed + runs - 1")
    parser.add_argument("--generations", type=int, default=300)
    parser.add_argument("--pop", type=int, default=150)
    parser.add_argument("--criteria", nargs="+", default=["a", "b"], choices=sorted(CRITERIA))
    parser.add_argument("--libraries", nargs="+", default=["jaxneat", "neat-python"],
                        choices=["jaxneat", "neat-python"])
    parser.add_argument("--preset", default="paper")
    parser.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="jaxneat config overrides")
    parser.add_argument("--quiet", action="store_true", help="no line per run")
    args = parser.parse_args(argv)

    config = NEATConfig.preset(args.preset, num_inputs=2, num_outputs=1, pop_size=args.pop,
                               **parse_overrides(args.set))
    print(f"jaxneat preset {args.preset!r}, overrides {parse_overrides(args.set)}; "
          f"neat-python stock XOR config (examples/xor/config-feedforward), pop {args.pop}")
    runners = {"jaxneat": lambda seed, c: run_jaxneat(config, seed, c, args.generations),
               "neat-python": lambda seed, c: run_neat_python(neat_python_config(args.pop), seed, c,
                                                              args.generations)}
    for criterion in args.criteria:
        results = {}
        for library in args.libraries:
            results[library] = []
            for seed in range(args.first_seed, args.first_seed + args.runs):
                outcome = runners[library](seed, criterion)
                results[library].append(outcome)
                if not args.quiet:
                    done = (f"{outcome.generations:3d} generations, {outcome.hidden} hidden, {outcome.enabled} "
                            "enabled" if outcome.generations else "not solved")
                    print(f"  ({criterion}) {library:<12} seed {seed:3d}: {done} ({outcome.seconds:.2f} s)",
                          flush=True)
        print_table(criterion, results, args.pop)


if __name__ == "__main__":
    main()

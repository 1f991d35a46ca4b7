"""Seconds per generation, split into evaluation and reproduction: jaxneat against neat-python 2.0.0.

Tasks (the same fitness and population for both libraries):
- ``xor``: 2-input XOR, fitness 4 - sum (output - target)^2, at populations 150, 1,000 and 10,000;
- ``regression``: 19,683 samples x 21 inputs -> 9 outputs (the size of the arm's angle-activation training
  set; synthetic data with a fixed seed: targets logistic(x @ A) for a fixed random A), fitness 1 / (1 + MSE),
  population 1,000.

jaxneat: ``paper`` preset (``--preset neat-python``: the settings of neat-python's config); evaluation = host compile of the population + the jitted device evaluation (until
the fitness is on the host), reproduction = ``tell``. neat-python: its stock XOR example config (adapted to the
task's inputs and outputs); evaluation = building its networks and activating them, reproduction = the rest of
``Population.run`` for one generation. Medians over the measured generations, after warm-up generations (which
also compile jaxneat's evaluator for the shapes met early). neat-python's evaluation on the regression set is
measured on a sample of genomes and scaled to the whole population (it is pure Python: about a second per
genome); the table says so.

    python -m experiments.bench.generation_time
    python -m experiments.bench.generation_time --tasks xor:1000 --generations 5
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

from experiments.bench.xor import XOR_X, XOR_Y, neat_python_config
from jaxneat import NEAT, NEATConfig, forward_population, population_loss
from jaxneat.config import PRESETS

REGRESSION_SAMPLES, REGRESSION_INPUTS, REGRESSION_OUTPUTS = 19_683, 21, 9


def regression_data(seed: int = 0):
    rng = np.random.default_rng(seed)
    x = rng.random((REGRESSION_SAMPLES, REGRESSION_INPUTS))
    a = rng.normal(0.0, 1.0, (REGRESSION_INPUTS, REGRESSION_OUTPUTS)) / np.sqrt(REGRESSION_INPUTS)
    return x, 1.0 / (1.0 + np.exp(-4.0 * (x - 0.5) @ a))


def squared_error(prediction, target):
    return jnp.sum(jnp.square(prediction - target))


@jax.jit
def xor_fitness(nets):
    out = forward_population(nets, jnp.asarray(XOR_X, jnp.float32))[..., 0]
    return 4.0 - jnp.sum(jnp.square(out - jnp.asarray(XOR_Y, jnp.float32)), axis=1)


def jaxneat_generations(task, pop_size, warmup, generations, seed=0, preset="paper"):
    """(eval seconds, reproduction seconds) of the measured generations, and the final state."""
    if task == "xor":
        config = NEATConfig.preset(preset, num_inputs=2, num_outputs=1, pop_size=pop_size)
        evaluate = xor_fitness
    else:
        config = NEATConfig.preset(preset, num_inputs=REGRESSION_INPUTS, num_outputs=REGRESSION_OUTPUTS,
                                   pop_size=pop_size)
        x, y = (jnp.asarray(v, jnp.float32) for v in regression_data())
        scale = 1.0 / (REGRESSION_SAMPLES * REGRESSION_OUTPUTS)

        def evaluate(nets):
            return 1.0 / (1.0 + scale * population_loss(nets, x, y, squared_error, chunk_size=2048))

    neat = NEAT(config)
    state = neat.init(seed)
    eval_s, repro_s = [], []
    for generation in range(warmup + generations):
        start = time.perf_counter()
        nets = neat.networks(state)
        fitness = np.asarray(evaluate(nets))
        evaluated = time.perf_counter()
        state, info = neat.tell(state, fitness)
        if generation >= warmup:
            eval_s.append(evaluated - start)
            repro_s.append(info["reproduction_seconds"])
    return eval_s, repro_s, state


def neat_python_generations(task, pop_size, warmup, generations, eval_sample=None, seed=0):
    """(eval seconds, reproduction seconds) per measured generation; eval scaled up from ``eval_sample``
    genomes when given."""
    import neat  # optional (the bench extra): imported only by the comparison that needs it

    if task == "xor":
        config = neat_python_config(pop_size)
        inputs, targets = XOR_X, XOR_Y[:, None]
    else:
        config = neat_python_config(pop_size)
        config.genome_config.num_inputs = REGRESSION_INPUTS
        config.genome_config.num_outputs = REGRESSION_OUTPUTS
        config.genome_config.input_keys = [-i - 1 for i in range(REGRESSION_INPUTS)]
        config.genome_config.output_keys = list(range(REGRESSION_OUTPUTS))
        inputs, targets = regression_data()
    inputs_list = inputs.tolist()
    eval_times = []

    def evaluate(genomes, cfg):
        start = time.perf_counter()
        chosen = genomes if eval_sample is None else genomes[:eval_sample]
        for _, g in chosen:
            net = neat.nn.FeedForwardNetwork.create(g, cfg)
            outputs = np.array([net.activate(x) for x in inputs_list])
            mse = float(np.mean((outputs - targets) ** 2))
            g.fitness = 4.0 - 4.0 * mse if task == "xor" else 1.0 / (1.0 + mse)
        for _, g in genomes[len(chosen):]:  # not evaluated: fitness of a random evaluated genome
            g.fitness = chosen[np.random.randint(len(chosen))][1].fitness
        eval_times.append((time.perf_counter() - start) * len(genomes) / len(chosen))

    population = neat.Population(config, seed=seed)
    eval_s, repro_s = [], []
    for generation in range(warmup + generations):
        start = time.perf_counter()
        population.run(evaluate, 1)
        total = time.perf_counter() - start
        if generation >= warmup:
            scaled_eval = eval_times[-1]
            measured_eval = scaled_eval if eval_sample is None else scaled_eval * eval_sample / pop_size
            eval_s.append(scaled_eval)
            repro_s.append(total - measured_eval)
    return eval_s, repro_s


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tasks", nargs="+", default=["xor:150", "xor:1000", "xor:10000", "regression:1000"],
                        help="task:population")
    parser.add_argument("--preset", choices=sorted(PRESETS), default="paper",
                        help="jaxneat's preset; 'neat-python' has the settings of neat-python's config (the same "
                             "algorithm on both sides), 'paper' the NEAT paper's (at pop 1,000 its threshold of 1.5 "
                             "gives hundreds of species, and speciation costs P x species distances)")
    parser.add_argument("--warmup", type=int, default=8, help="jaxneat warm-up generations")
    parser.add_argument("--generations", type=int, default=10, help="jaxneat measured generations")
    parser.add_argument("--neat-python-generations", type=int, default=5)
    parser.add_argument("--neat-python-eval-sample", type=int, default=10,
                        help="genomes evaluated by neat-python on the regression task (scaled to the population)")
    args = parser.parse_args(argv)

    rows = []
    for item in args.tasks:
        task, pop = item.split(":")
        pop = int(pop)
        big = pop >= 10_000 or task == "regression"
        j_eval, j_repro, state = jaxneat_generations(task, pop, args.warmup, args.generations, preset=args.preset)
        sample = args.neat_python_eval_sample if task == "regression" else None
        n_gens = max(2, args.neat_python_generations // (2 if big else 1))
        n_eval, n_repro = neat_python_generations(task, pop, 1, n_gens, eval_sample=sample)
        rows.append((task, pop, np.median(j_eval), np.median(j_repro), np.median(n_eval), np.median(n_repro),
                     sample, state))
        print(f"  measured {task} pop {pop}: jaxneat {len(j_eval)} generations (hidden "
              f"{state.population.hidden_count().mean():.2f}, {len(state.species.ids)} species, capacities {state.population.node_capacity}/"
              f"{state.population.conn_capacity}), neat-python {len(n_eval)} generations", flush=True)

    header = (f"{'task':<11}{'pop':>7} | {'jaxneat eval':>12}{'repro':>9}{'total':>9} | {'neat-py eval':>12}"
              f"{'repro':>9}{'total':>9} | {'speed-up total':>14}{'eval':>8}{'repro':>8}")
    print("\nSeconds per generation (medians; ms):")
    print(header)
    print("-" * len(header))
    for task, pop, je, jr, ne, nr, sample, _ in rows:
        note = f"  (neat-python eval scaled from {sample} genomes)" if sample else ""
        print(f"{task:<11}{pop:>7} | {1e3 * je:>12.1f}{1e3 * jr:>9.1f}{1e3 * (je + jr):>9.1f} | {1e3 * ne:>12.1f}"
              f"{1e3 * nr:>9.1f}{1e3 * (ne + nr):>9.1f} | {(ne + nr) / (je + jr):>13.1f}x{ne / je:>7.1f}x"
              f"{nr / jr:>7.1f}x{note}", flush=True)
    print("\nTargets: >= 10x per generation at xor pop 1000, >= 100x on the regression set, jaxneat "
          "reproduction at pop 1000 within 20 ms.")


if __name__ == "__main__":
    main()

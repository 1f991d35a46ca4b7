"""Compiles and wall time of whole XOR runs: how often a user's jitted fitness compiles, and where a
generation's time goes (networks / fitness / tell), against neat-python 2.0.0 in the same process.

Each population size runs ``--generations`` generations of the ``paper`` preset (fitness 4 - sum (o - t)^2,
no early stop, so the topology keeps growing) twice in one process with the same config and seed: the
first run counts the compiles a new process pays, the second those left once the compiled code is cached.
Two user fitness functions are counted, each ``jax.jit``-ed once at module level: one through
``forward_population``, one through ``jax.vmap(forward)``; a compile is a trace of the function (a Python
counter inside it). The generation split is measured on the ``forward_population`` fitness; neat-python runs
its stock XOR config for ``--neat-python-generations`` generations interleaved with the first run, one of its
generations after each of jaxneat's, so that both sides see the same machine (a shared machine's speed can
change within a minute).
``--preset neat-python`` runs jaxneat with the settings of that config instead (its deletions included), for
a comparison of the same algorithm; the differences that remain are listed with the preset
(``jaxneat.config``).

    python -m experiments.bench.compiles
    python -m experiments.bench.compiles --preset neat-python
    python -m experiments.bench.compiles --pops 150 --generations 30 --neat-python-generations 0
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from experiments.bench.xor import XOR_X, XOR_Y, neat_python_config
from jaxneat import NEAT, NEATConfig, forward, forward_population

TRACES = {"forward_population": 0, "vmap(forward)": 0}
X = jnp.asarray(XOR_X, jnp.float32)
Y = jnp.asarray(XOR_Y, jnp.float32)


@jax.jit
def fitness_population(nets):
    TRACES["forward_population"] += 1
    out = forward_population(nets, X)[..., 0]
    return 4.0 - jnp.sum(jnp.square(out - Y), axis=1)


@jax.jit
def fitness_vmap(nets):
    TRACES["vmap(forward)"] += 1
    out = jax.vmap(forward, in_axes=(0, None))(nets, X)[..., 0]
    return 4.0 - jnp.sum(jnp.square(out - Y), axis=1)


def jaxneat_run(pop_size: int, generations: int, seed: int = 0, preset: str = "paper",
                after_generation: Callable[[int], object] | None = None) -> dict:
    """Per-generation seconds of networks, fitness and tell, the compiles of both fitness functions, and the
    final population's size. ``after_generation(g)`` runs after generation g (0-based), outside the timing."""
    neat = NEAT(NEATConfig.preset(preset, num_inputs=2, num_outputs=1, pop_size=pop_size))
    before = dict(TRACES)
    state = neat.init(seed)
    split = {"networks": [], "fitness": [], "tell": [], "total": []}
    for generation in range(generations):
        start = time.perf_counter()
        nets = neat.networks(state)
        built = time.perf_counter()
        fitness = np.asarray(fitness_population(nets))
        evaluated = time.perf_counter()
        state, _ = neat.tell(state, fitness)
        told = time.perf_counter()
        fitness_vmap(nets).block_until_ready()  # counted, not timed
        for key, seconds in (("networks", built - start), ("fitness", evaluated - built),
                             ("tell", told - evaluated), ("total", told - start)):
            split[key].append(seconds)
        if after_generation is not None:
            after_generation(generation)
    pop = state.population
    return {"split": {k: np.array(v) for k, v in split.items()},
            "compiles": {k: TRACES[k] - before[k] for k in TRACES},
            "capacity": (pop.node_capacity, pop.conn_capacity),
            "hidden": float(pop.hidden_count().mean())}


def neat_python_stepper(pop_size: int, seed: int = 0) -> Callable[[], float]:
    """A function that runs the next generation of neat-python's stock XOR config (fitness 4 - sum (o - t)^2)
    and returns its seconds."""
    import neat  # optional (the bench extra): imported only by the comparison that needs it

    config = neat_python_config(pop_size)
    inputs = XOR_X.tolist()

    def evaluate(genomes, cfg):
        for _, g in genomes:
            net = neat.nn.FeedForwardNetwork.create(g, cfg)
            out = np.array([net.activate(x)[0] for x in inputs])
            g.fitness = 4.0 - float(np.sum((out - XOR_Y) ** 2))

    population = neat.Population(config, seed=seed)

    def step() -> float:
        start = time.perf_counter()
        population.run(evaluate, 1)
        return time.perf_counter() - start

    return step


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--pops", type=int, nargs="+", default=[150, 1000])
    parser.add_argument("--generations", type=int, default=100)
    parser.add_argument("--neat-python-generations", type=int, default=50)
    parser.add_argument("--preset", choices=("paper", "neat-python"), default="paper", help="jaxneat's preset")
    args = parser.parse_args(argv)
    ms = lambda a: f"{1e3 * float(a):.1f}"
    for pop in args.pops:
        n = min(args.neat_python_generations, args.generations - 1)
        npy = []
        for run in ("first", "second"):
            step = neat_python_stepper(pop) if run == "first" and n > 0 else None

            def after(generation, step=step):
                if step is not None and generation <= n:  # neat-python's generations 1 .. n + 1, each after jaxneat's
                    npy.append(step())
            r = jaxneat_run(pop, args.generations, preset=args.preset, after_generation=after)
            s = r["split"]
            steady = slice(1, None)
            print(f"xor pop {pop}, {args.preset} preset, {run} run, {args.generations} generations: compiles "
                  f"forward_population {r['compiles']['forward_population']}, vmap(forward) "
                  f"{r['compiles']['vmap(forward)']}; capacities {r['capacity']}, mean hidden {r['hidden']:.2f}")
            print(f"  median ms: networks {ms(np.median(s['networks']))}, fitness {ms(np.median(s['fitness']))}, "
                  f"tell {ms(np.median(s['tell']))}, total {ms(np.median(s['total']))}; mean total after the "
                  f"first generation {ms(s['total'][steady].mean())} (compiles included), wall "
                  f"{s['total'].sum():.2f} s", flush=True)
            if run == "first":
                first_total = s["total"]
        if n > 0:
            npy = np.array(npy)
            jax_mean = first_total[1:n + 1].mean()
            print(f"  neat-python pop {pop}: median {ms(np.median(npy[1:]))} ms, mean over generations 2..{n + 1} "
                  f"{ms(npy[1:].mean())} ms; jaxneat first run, same generations, compiles included: "
                  f"{ms(jax_mean)} ms -> {npy[1:].mean() / jax_mean:.1f}x", flush=True)
    print(f"load average {os.getloadavg()[0]:.2f} (machine shared)")


if __name__ == "__main__":
    main()

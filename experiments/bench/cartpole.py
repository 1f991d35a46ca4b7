"""Cart-pole: compiles, wall time and wall-to-solve of whole runs, jaxneat against evosax 0.3.2 (a fixed MLP
evolved by SNES and by OpenAI-ES) side by side in the same process.

The environment is gymnax's ``CartPole-v1`` when gymnax is installed, else the cart-pole of
``experiments.envs.cart_pole`` (the same equations and constants; ``--env`` picks one). Every library
evolves a population of ``--pop`` controllers for ``--generations`` generations (no early stop) per seed;
a controller's fitness is its mean return over ``--episodes`` episodes of at most 500 steps, the episodes
drawn from the generation's key and shared by the whole population; the action is the argmax of two
outputs.

- jaxneat: the ``paper`` preset (``--preset``; 4 inputs, 2 outputs), fitness the mean of
  ``jaxneat.envs.episode_returns`` (what ``evaluate_episodes`` gives) with ``NEAT.generation_key``; each
  generation is split into networks (host: the device arrays), fitness (the jitted episodes, until the
  fitness is on the host) and ``tell`` (host: reproduction).
- evosax: an MLP 4-16-2 (tanh hidden layer, 114 weights, mean initialised to zero), one jitted
  ask-evaluate-tell step per generation over the same episodes (the same key scheme as ``jaxneat.envs``),
  SNES with evosax's defaults and OpenAI-ES with Adam (learning rate 0.05) and a fixed noise standard
  deviation of 0.1 (set here, not tuned; evosax's defaults are SGD at 1e-3 and 1.0); the fitness handed to
  evosax is the negated return (evosax minimises).

Compiles are traces of each library's jitted function (a Python counter inside it), counted per seed: the
first seed pays the compiles of a new process, later seeds reuse the compiled code. Solved: the best
controller of a generation has a mean return >= 475 over that generation's episodes (the reward threshold of
Gymnasium's ``CartPole-v1``, which Gymnasium judges over 100 episodes; gymnax defines none); "gens to
solve" counts the initial population as generation 1, "wall to solve" is the wall time up to the end of that
generation, compiles included. Steady state: the median generation after the first. The episode loop runs
until the population's longest episode ends, so a generation's time depends on how well the population
balances; "eval us/step" divides the evaluation time by the loop's steps to compare the libraries' cost of
one step of all P x episodes.

    python -m experiments.bench.cartpole                          # 3 seeds, 100 generations, pop 150
    python -m experiments.bench.cartpole --generations 3 --seeds 1   # smoke check
    python -m experiments.bench.cartpole --libraries jaxneat --seeds 5 --json /tmp/cartpole.json
"""

from __future__ import annotations

import argparse
import functools
import importlib.metadata
import os
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optax

from experiments.envs.cart_pole import CartPole
from experiments.runfolder import write_json
from jaxneat import NEAT, NEATConfig, ConfigError, episode_returns

SOLVED_RETURN = 475.0  # CartPole-v1's reward_threshold in Gymnasium's registry
MAX_STEPS = 500  # CartPole-v1's episode length
HIDDEN = 16  # the evosax MLP's hidden units
LIBRARIES = ("jaxneat", "SNES", "OpenES")
TRACES = dict.fromkeys(LIBRARIES, 0)


def make_env(choice: str):
    """(env, env_params, description) for ``--env`` auto / gymnax / builtin."""
    if choice in ("auto", "gymnax"):
        try:
            import gymnax
        except ImportError:
            if choice == "gymnax":
                _fail("--env gymnax: gymnax is not installed (pip install '.[envs]')")
        else:
            env, env_params = gymnax.make("CartPole-v1")
            return env, env_params, f"gymnax {importlib.metadata.version('gymnax')} CartPole-v1"
    env = CartPole()
    return env, env.default_params, "experiments.envs.cart_pole (CartPole-v1 constants)"


# --------------------------------------------------------------------------------------------------------
# jaxneat
# --------------------------------------------------------------------------------------------------------


@functools.partial(jax.jit, static_argnames=("env", "num_episodes"))
def neat_fitness(nets, key, env_params, *, env, num_episodes: int):
    """(fitness (P,): the mean return, as ``jaxneat.envs.evaluate_episodes`` gives it; the longest episode)."""
    TRACES["jaxneat"] += 1
    returns = episode_returns(nets, env, env_params, key, num_episodes=num_episodes, max_steps=MAX_STEPS)
    return jnp.mean(returns, axis=1), jnp.max(returns)


def jaxneat_run(config: NEATConfig, env, env_params, seed: int, generations: int, episodes: int) -> dict:
    before = TRACES["jaxneat"]
    start = time.perf_counter()
    neat = NEAT(config)
    state = neat.init(seed)
    split = {"networks": [], "fitness": [], "tell": []}
    best, loop_steps, grown = [], [], 0
    for _ in range(generations):
        begin = time.perf_counter()
        nets = neat.networks(state)
        built = time.perf_counter()
        fitness, longest = neat_fitness(nets, neat.generation_key(state), env_params, env=env,
                                        num_episodes=episodes)
        fitness = np.asarray(fitness)
        evaluated = time.perf_counter()
        state, info = neat.tell(state, fitness)
        told = time.perf_counter()
        for part, seconds in (("networks", built - begin), ("fitness", evaluated - built), ("tell", told - evaluated)):
            split[part].append(seconds)
        best.append(float(fitness.max()))
        loop_steps.append(int(longest))
        grown += info["grown_nodes"] + info["grown_conns"]
    wall = time.perf_counter() - start
    generation = np.sum([split[p] for p in split], axis=0)
    pop = state.population
    return {"library": "jaxneat", "seed": seed, "compiles": TRACES["jaxneat"] - before, "wall_s": wall,
            "setup_s": wall - float(generation.sum()), "generation_s": generation.tolist(),
            "split_s": split, "best_return": best, "loop_steps": loop_steps,
            "capacity_growths": grown, "capacities": [pop.node_capacity, pop.conn_capacity],
            "final_hidden_mean": float(pop.hidden_count().mean())}


# --------------------------------------------------------------------------------------------------------
# evosax: a fixed MLP
# --------------------------------------------------------------------------------------------------------


def mlp_zeros(num_inputs: int, num_outputs: int) -> dict:
    return {"hidden": {"w": jnp.zeros((num_inputs, HIDDEN)), "b": jnp.zeros(HIDDEN)},
            "out": {"w": jnp.zeros((HIDDEN, num_outputs)), "b": jnp.zeros(num_outputs)}}


def mlp_action(weights: dict, obs):
    hidden = jnp.tanh(obs @ weights["hidden"]["w"] + weights["hidden"]["b"])
    return jnp.argmax(hidden @ weights["out"]["w"] + weights["out"]["b"])


def mlp_episode_return(weights: dict, env, env_params, key):
    """One episode's return with ``jaxneat.envs``'s key scheme: ``key`` splits into the reset key and the step
    key, step ``t`` gets ``fold_in(step key, t)``; the loop ends at done (gymnax's auto-reset never runs)."""
    reset_key, step_key = jax.random.split(key)
    obs, env_state = env.reset(reset_key, env_params)

    def running(carry):
        t, _, _, done, _ = carry
        return (t < MAX_STEPS) & ~done

    def body(carry):
        t, obs, env_state, _, total = carry
        result = env.step(jax.random.fold_in(step_key, t), env_state, mlp_action(weights, obs), env_params)
        done = result[3] | result[4] if len(result) == 6 else result[3]  # gymnax 1.x: terminated, truncated
        return t + 1, result[0], result[1], jnp.asarray(done, bool), total + result[2]

    carry = (jnp.int32(0), obs, env_state, jnp.bool_(False), jnp.float32(0.0))
    return jax.lax.while_loop(running, body, carry)[-1]


@functools.partial(jax.jit, static_argnames=("strategy", "env", "num_episodes"))
def es_generation(strategy, es_state, es_params, key, env_params, *, env, num_episodes: int):
    """One generation: ask, the (P,) mean returns over episodes shared by the population, tell; (state, mean
    returns, the longest episode)."""
    TRACES[_es_name(strategy)] += 1
    ask_key, episode_key, tell_key = jax.random.split(key, 3)
    population, es_state = strategy.ask(ask_key, es_state, es_params)
    episode_keys = jax.random.split(episode_key, num_episodes)
    returns = jax.vmap(lambda w: jax.vmap(lambda k: mlp_episode_return(w, env, env_params, k))(episode_keys))(
        population)
    fitness = jnp.mean(returns, axis=1)
    es_state, _ = strategy.tell(tell_key, population, -fitness, es_state, es_params)
    return es_state, fitness, jnp.max(returns)


def _es_name(strategy) -> str:
    return "SNES" if type(strategy).__name__ == "SNES" else "OpenES"


def make_strategies(pop_size: int, names) -> dict:
    from evosax.algorithms import SNES, Open_ES  # an optional extra (bench): imported only when compared

    solution = mlp_zeros(4, 2)
    made = {"SNES": lambda: SNES(pop_size, solution),
            "OpenES": lambda: Open_ES(pop_size, solution, optimizer=optax.adam(0.05),
                                      std_schedule=optax.constant_schedule(jnp.float32(0.1)))}
    return {name: made[name]() for name in names if name in made}


def evosax_run(strategy, env, env_params, seed: int, generations: int, episodes: int) -> dict:
    name = _es_name(strategy)
    before = TRACES[name]
    start = time.perf_counter()
    init_key, key = jax.random.split(jax.random.PRNGKey(seed))
    es_params = strategy.default_params
    # evosax's init leaves some fields weakly typed, which its tell makes strong: a second compile of the
    # generation step, unless the state's types are made strong once here (and OpenAI-ES's noise schedule
    # returns a strongly typed value, see make_strategies).
    es_state = jax.tree.map(lambda a: jnp.asarray(a, a.dtype),
                            strategy.init(init_key, mlp_zeros(4, 2), es_params))
    seconds, best, loop_steps = [], [], []
    for generation in range(generations):
        begin = time.perf_counter()
        es_state, returns, longest = es_generation(strategy, es_state, es_params, jax.random.fold_in(key, generation),
                                          env_params, env=env, num_episodes=episodes)
        returns = np.asarray(returns)
        seconds.append(time.perf_counter() - begin)
        best.append(float(returns.max()))
        loop_steps.append(int(longest))
    wall = time.perf_counter() - start
    return {"library": name, "seed": seed, "compiles": TRACES[name] - before, "wall_s": wall,
            "setup_s": wall - float(np.sum(seconds)), "generation_s": seconds, "best_return": best,
            "loop_steps": loop_steps}


# --------------------------------------------------------------------------------------------------------
# Summary and table
# --------------------------------------------------------------------------------------------------------


def solve_point(run: dict) -> tuple[int | None, float | None]:
    """(generations to solve, 1 = the initial population; wall seconds to the end of that generation)."""
    solved = np.flatnonzero(np.asarray(run["best_return"]) >= SOLVED_RETURN)
    if solved.size == 0:
        return None, None
    g = int(solved[0])
    return g + 1, run["setup_s"] + float(np.sum(run["generation_s"][:g + 1]))


def summarise(runs: list[dict]) -> dict:
    solves = [solve_point(r) for r in runs]
    solved = [s for s in solves if s[0] is not None]
    steady = [float(np.median(r["generation_s"][1:])) for r in runs if len(r["generation_s"]) > 1]
    # Evaluation seconds per step of the episode loop (which runs until the population's longest episode ends):
    # the evaluation's cost with the episode lengths, which evolution sets, taken out.
    per_step = [float(np.median(np.asarray(r["split_s"]["fitness"] if "split_s" in r else r["generation_s"])[1:]
                                / np.asarray(r["loop_steps"][1:]))) for r in runs if len(r["generation_s"]) > 1]
    summary = {
        "seeds": len(runs),
        "compiles": [r["compiles"] for r in runs],
        "wall_first_s": runs[0]["wall_s"],
        "wall_next_s": float(np.mean([r["wall_s"] for r in runs[1:]])) if len(runs) > 1 else float("nan"),
        "steady_generation_s": float(np.median(steady)) if steady else float("nan"),
        "steady_loop_step_s": float(np.median(per_step)) if per_step else float("nan"),
        "mean_loop_steps": float(np.mean([np.mean(r["loop_steps"]) for r in runs])),
        "solved": len(solved),
        "generations_to_solve": float(np.mean([s[0] for s in solved])) if solved else float("nan"),
        "wall_to_solve_s": float(np.mean([s[1] for s in solved])) if solved else float("nan"),
        "best_return": float(np.mean([max(r["best_return"]) for r in runs])),
    }
    if "split_s" in runs[0]:
        summary["steady_split_s"] = {part: float(np.median([np.median(r["split_s"][part][1:]) for r in runs]))
                                     for part in runs[0]["split_s"]} if steady else {}
    return summary


def format_table(summaries: dict[str, dict]) -> str:
    base = summaries.get("jaxneat")
    ms = lambda s: f"{1e3 * s:.1f}" if np.isfinite(s) else "-"
    us = lambda s: f"{1e6 * s:.0f}" if np.isfinite(s) else "-"
    header = (f"{'library':<9}{'compiles':>10}{'wall 1st s':>12}{'x':>6}{'wall next s':>13}{'x':>6}"
              f"{'median gen ms':>15}{'x':>6}{'eval us/step':>14}{'x':>6}{'solved':>8}{'gens to solve':>15}"
              f"{'wall to solve s':>17}{'x':>6}{'best return':>13}")
    lines = [header, "-" * len(header)]
    ratio = lambda key, s: (f"{s[key] / base[key]:.2f}" if base and base is not s and np.isfinite(s[key])
                            and np.isfinite(base[key]) else "")
    for name, s in summaries.items():
        compiles = "/".join(str(c) for c in s["compiles"])
        solved_in = f"{s['generations_to_solve']:.1f}" if s["solved"] else "-"
        wall_solve = f"{s['wall_to_solve_s']:.2f}" if s["solved"] else "-"
        wall_next = f"{s['wall_next_s']:.2f}" if np.isfinite(s["wall_next_s"]) else "-"
        lines.append(f"{name:<9}{compiles:>10}{s['wall_first_s']:>12.2f}{ratio('wall_first_s', s):>6}{wall_next:>13}"
                     f"{ratio('wall_next_s', s):>6}{ms(s['steady_generation_s']):>15}"
                     f"{ratio('steady_generation_s', s):>6}{us(s['steady_loop_step_s']):>14}"
                     f"{ratio('steady_loop_step_s', s):>6}{s['solved']:>4}/{s['seeds']:<3}{solved_in:>15}"
                     f"{wall_solve:>17}{ratio('wall_to_solve_s', s):>6}{s['best_return']:>13.1f}")
    if base and base.get("steady_split_s"):
        split = base["steady_split_s"]
        lines.append(f"jaxneat median split ms: networks {ms(split['networks'])} (host), fitness "
                     f"{ms(split['fitness'])} (device), tell {ms(split['tell'])} (host)")
    lines.append("compiles per seed; wall: a whole run, compiles included, of the first seed (a new process) and "
                 "the mean of the next seeds (compiled code reused); x: evosax / jaxneat; median gen: over every "
                 "seed's generations after the first; eval us/step: the evaluation's median time per step of the "
                 "episode loop (it runs until the population's longest episode ends); gens and wall to solve: "
                 "mean over the solved seeds; best return: mean over seeds of the run's best generation")
    return "\n".join(lines)


def _fail(message: str):
    print(f"error: {message}", file=sys.stderr)
    raise SystemExit(2)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--generations", type=int, default=100)
    parser.add_argument("--seeds", type=int, default=3, help="seeds 0 .. seeds - 1")
    parser.add_argument("--pop", type=int, default=150)
    parser.add_argument("--episodes", type=int, default=2, help="episodes per controller and generation")
    parser.add_argument("--preset", default="paper", help="jaxneat preset")
    parser.add_argument("--env", default="auto", help="auto (gymnax if installed), gymnax or builtin")
    parser.add_argument("--libraries", nargs="+", default=list(LIBRARIES), help=" ".join(LIBRARIES))
    parser.add_argument("--json", type=Path, default=None, help="write every run and the summary to this file")
    args = parser.parse_args(argv)
    if min(args.generations, args.seeds, args.episodes) < 1:
        _fail(f"--generations, --seeds and --episodes must be >= 1, got {args.generations}, {args.seeds}, "
              f"{args.episodes}")
    if args.pop < 2 or (args.pop % 2 and "OpenES" in args.libraries):
        _fail(f"--pop must be >= 2, and even for OpenES (antithetic pairs), got {args.pop}")
    if args.env not in ("auto", "gymnax", "builtin"):
        _fail(f"--env must be auto, gymnax or builtin, got {args.env!r}")
    unknown = [name for name in args.libraries if name not in LIBRARIES]
    if unknown:
        _fail(f"--libraries: unknown {', '.join(unknown)} (choose from {', '.join(LIBRARIES)})")
    if args.json is not None and not args.json.parent.is_dir():
        _fail(f"--json: folder {str(args.json.parent)!r} does not exist")
    try:
        config = NEATConfig.preset(args.preset, num_inputs=4, num_outputs=2, pop_size=args.pop)
    except (ConfigError, ValueError) as error:
        _fail(str(error))
    es_names = [name for name in args.libraries if name != "jaxneat"]
    try:
        strategies = make_strategies(args.pop, es_names) if es_names else {}
    except ImportError:
        _fail("evosax is not installed (pip install '.[bench]'), or pass --libraries jaxneat")
    env, env_params, env_name = make_env(args.env)
    load_before = os.getloadavg()[0]
    print(f"cart-pole: {env_name}; pop {args.pop}, {args.generations} generations, seeds 0..{args.seeds - 1}, "
          f"{args.episodes} episodes of at most {MAX_STEPS} steps; jaxneat preset {args.preset!r}; solved: best "
          f"mean return >= {SOLVED_RETURN:g}", flush=True)
    runs = {}
    for name in args.libraries:
        runs[name] = []
        for seed in range(args.seeds):
            if name == "jaxneat":
                run = jaxneat_run(config, env, env_params, seed, args.generations, args.episodes)
            else:
                run = evosax_run(strategies[name], env, env_params, seed, args.generations, args.episodes)
            runs[name].append(run)
            solved_at = solve_point(run)[0]
            print(f"  {name:<8} seed {seed}: {run['compiles']} compiles, wall {run['wall_s']:.2f} s, best return "
                  f"{max(run['best_return']):.1f}, " + (f"solved at generation {solved_at}" if solved_at else
                                                       "not solved"), flush=True)
    summaries = {name: summarise(r) for name, r in runs.items()}
    load_after = os.getloadavg()[0]
    print()
    print(format_table(summaries))
    print(f"load average {load_before:.2f} before, {load_after:.2f} after (machine shared); "
          f"jax {jax.__version__}, {jax.devices()[0].platform}")
    if args.json is not None:
        write_json(args.json, {"task": {"env": env_name, "pop_size": args.pop, "generations": args.generations,
                                        "seeds": args.seeds, "episodes": args.episodes, "max_steps": MAX_STEPS,
                                        "preset": args.preset, "solved_return": SOLVED_RETURN},
                               "load_average": [load_before, load_after], "runs": runs, "summary": summaries})
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()

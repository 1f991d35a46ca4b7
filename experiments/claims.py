"""Kind "claims": the paper's "not enough data" claim measured, and gradient refinement of NEAT.

The paper (section III.E) says fixed-topology networks "behave badly when there is not enough data" while
NEAT networks "perform pretty well", without measuring either. This experiment measures it:

1. Claims (stage `claims.SET`): for each training set (Position-Angle: `datasets.position_angle_paper`;
   Angle-Activation: the paper's 3^9 grid `datasets.angle_activation_paper`; Position-Activation:
   `datasets.position_activation`, Table I's set) and each training-subset size n (down to the paper's 10
   samples), `seeds` random subsets of the pool; on each, NEAT (`neat.generations` x `neat.pop_size`) and
   the MLPs of `mlp.hidden` (`experiments.baselines`: Adam, early stopping on a validation split of the
   same n samples, every seed in one vmapped call). Reported: training fitness (on the n samples) and
   held-out fitness (a disjoint test set), both the NEAT regression fitness 1 / (1 + NRMSE)
   (`experiments.tasks.regression_fitness`), mean and 95 % confidence interval (Student t) over seeds,
   parameters (MLP: weights and biases; NEAT: enabled connections plus hidden and output nodes), wall time.
   Held-out sets: Position-Angle tracks to other targets (another seed); Position-Activation other spread
   targets; Angle-Activation grid rows held out at random (every row has its own random arm state).
2. Refinement (stage `refinement.SET`, Position-Angle and the working Angle-Activation set, the
   behaviour-cloning labels of `datasets.angle_activation_working`, the one that works in closed loop): plain
   NEAT against NEAT with gradient refinement (`jaxneat.refine`, Lamarckian and Baldwinian) over several
   seeds, same budgets; training and held-out fitness, wall time and the refinement's share. The MLPs are
   trained on the same full pools (for the closed-loop check). A Baldwinian run's controller is its
   champion refined once more (the network its fitness was measured on).
3. Reach (stage `reach`): every controller of stage 2 in the same control loop (`experiments.control`,
   MSAP) on held-out targets (`experiments.reach_metrics.held_out_targets`, disjoint from the Position-Angle
   training targets), from rest at the reference posture: Position-Angle networks with the classical
   Angle-Activation stage, Angle-Activation networks with the damped least-squares Position-Angle stage,
   and the reference pair. Success = held below 1 cm over the last 10 steps; median final error.

Files: RUN_DIR/claims.md (tables), figures/claims_heldout.png (held-out fitness against training-set size,
log x, one line per method and set), figures/refinement.png, metrics.json (everything), controllers/
(refinement-stage genomes, MLP parameters as npz).
"""

from __future__ import annotations

import dataclasses
import functools
import time

import jax.numpy as jnp
import numpy as np
from matplotlib.figure import Figure

import jaxarm
from experiments import baselines, control, datasets, features, reach_metrics, reference, stats, tasks
from experiments.figures import save_png
from experiments.runfolder import RunFolder
from experiments.schema import ConfigError, ExperimentConfig, neat_config, option
from experiments.training import arm_params
from jaxneat import NEAT, Population, compile_networks, load_genome, save_genome
from jaxneat.genome_io import save_npz, write_atomically
from jaxneat.refine import refine_genome, regression_refinement
from jaxneat.report import Reporter

CLAIM_SETS = ("position_angle", "angle_activation", "position_activation")
REFINE_SETS = ("position_angle", "angle_activation_working")
MODES = ("plain", "lamarckian", "baldwinian")


# ---------------------------------------------------------------------------------------------------------
# Schema
# ---------------------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class ClaimsDataConfig:
    sets: tuple[str, ...] = option(list(CLAIM_SETS), "training sets of the claims tables", choices=CLAIM_SETS)
    sizes: tuple[int, ...] = option([10, 100, 1000, 4000], "training-subset sizes (each capped at the set's "
                                    "pool; the paper's Table I uses 10)", low=2)
    seeds: int = option(10, "random subsets (and NEAT / MLP seeds) per size", low=2)
    test_size: int = option(2000, "held-out samples per set (at most)", low=1)
    position_activation_pool: int = option(1000, "Position-Activation pool: spread targets (the paper: 10)", low=2)

    def check(self, path):
        if not self.sets or len(set(self.sets)) != len(self.sets):
            raise ConfigError(f"{path}.sets: must be distinct names, got {list(self.sets)}")
        if list(self.sizes) != sorted(set(self.sizes)):
            raise ConfigError(f"{path}.sizes: must be increasing and distinct, got {list(self.sizes)}")


@dataclasses.dataclass(frozen=True)
class ClaimsMLPConfig:
    hidden: tuple[str, ...] = option(["8", "32x32", "64x64"], "MLP hidden layers, e.g. '32x32' (tanh)")
    learning_rate: float = option(0.01, "Adam learning rate", low=0.0, low_open=True)
    max_steps: int = option(1500, "Adam steps at most", low=1)
    patience: int = option(150, "early stopping: steps without a better validation loss", low=1)
    batch_size: int = option(0, "minibatch size (0: full batch)", low=0)
    validation_fraction: float = option(0.2, "fraction of each training subset held out for early stopping",
                                        low=0.0, high=0.5, low_open=True)

    def check(self, path):
        for i, text in enumerate(self.hidden):
            try:
                baselines.parse_hidden(text)
            except ValueError as error:
                raise ConfigError(f"{path}.hidden.{i}: {error}") from None

    def training(self, hidden: str) -> baselines.MLPTraining:
        return baselines.MLPTraining(baselines.parse_hidden(hidden), self.learning_rate, self.max_steps,
                                     self.patience, self.batch_size)


@dataclasses.dataclass(frozen=True)
class ClaimsNEATConfig:
    generations: int = option(40, "NEAT generations per run", low=1)
    pop_size: int = option(100, "NEAT population", low=2)
    position_angle: dict = option({"preset": "paper", **tasks.PA_NEAT_OVERRIDES}, "NEAT options, Position-Angle "
                                  "(default: the recommended tasks.PA_NEAT_OVERRIDES)")
    angle_activation: dict = option({"preset": "paper"}, "NEAT options, Angle-Activation grid (the paper's)")
    position_activation: dict = option({"preset": "paper"}, "NEAT options, Position-Activation (the paper's)")
    angle_activation_working: dict = option({"preset": "paper", **tasks.AA_NEAT_OVERRIDES}, "NEAT options, "
                                            "working Angle-Activation set (tasks.AA_NEAT_OVERRIDES)")

    def config(self, name: str, num_inputs: int, num_outputs: int, path: str, **extra):
        table = {k: list(v) if isinstance(v, tuple) else v for k, v in getattr(self, name).items()}
        return neat_config({**table, "pop_size": self.pop_size, **extra}, num_inputs, num_outputs, f"{path}.{name}")


@dataclasses.dataclass(frozen=True)
class RefinementStudyConfig:
    enabled: bool = option(True, "run the refinement study")
    sets: tuple[str, ...] = option(list(REFINE_SETS), "training sets", choices=REFINE_SETS)
    seeds: int = option(5, "NEAT seeds per mode", low=1)
    modes: tuple[str, ...] = option(list(MODES), "plain NEAT and the refinement modes", choices=MODES)
    generations: int = option(40, "NEAT generations per run", low=1)
    refine_every: int = option(5, "refine every this many generations", low=1)
    refine_steps: int = option(20, "Adam steps per refinement", low=1)
    refine_learning_rate: float = option(0.02, "Adam learning rate of the refinement", low=0.0, low_open=True)
    refine_top: int = option(1, "genomes refined per species", low=1)
    working_n_random: int = option(3000, "working Angle-Activation set: random states", low=0)
    working_n_loop: int = option(1500, "working Angle-Activation set: states of reference reaches", low=0)

    def refine_keys(self, mode: str) -> dict:
        if mode == "plain":
            return {}
        return dict(refine_every=self.refine_every, refine_steps=self.refine_steps,
                    refine_learning_rate=self.refine_learning_rate, refine_top=self.refine_top, refine_mode=mode)


@dataclasses.dataclass(frozen=True)
class ClaimsReachConfig:
    enabled: bool = option(True, "closed-loop check of the refinement-stage controllers and MLPs")
    n_targets: int = option(30, "held-out targets", low=1)
    seed: int = option(12345, "seed of the held-out targets", low=0)
    steps: int = option(60, "control steps (50 ms) per reach", low=10)
    epsilon_m: float = option(0.002, "MSAP stop radius, m", low=0.0)


@dataclasses.dataclass(frozen=True)
class ClaimsConfig(ExperimentConfig):
    experiment: str = option("claims", "experiment kind")
    data: ClaimsDataConfig = option(ClaimsDataConfig(), "training sets, subset sizes, seeds")
    mlp: ClaimsMLPConfig = option(ClaimsMLPConfig(), "fixed-topology baselines (experiments.baselines)")
    neat: ClaimsNEATConfig = option(ClaimsNEATConfig(), "NEAT budgets and options")
    refinement: RefinementStudyConfig = option(RefinementStudyConfig(), "gradient refinement study (jaxneat.refine)")
    reach: ClaimsReachConfig = option(ClaimsReachConfig(), "closed-loop reaching on held-out targets")

    def check(self, path):
        if self.reach.enabled and not self.refinement.enabled:
            raise ConfigError("reach.enabled: needs refinement.enabled = true (its controllers are reached with)")
        for name in set(self.data.sets) | set(self.refinement.sets if self.refinement.enabled else ()):
            self.neat.config(name, 2, 1, "neat")  # validates the table's keys and values


# ---------------------------------------------------------------------------------------------------------
# Data
# ---------------------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Scaled:
    """A set in network units: the training pool and the held-out test set; `features` (or None for
    Position-Activation, whose inputs are standardised by the pool's statistics)."""

    x: np.ndarray
    y: np.ndarray
    x_test: np.ndarray
    y_test: np.ndarray
    features: object
    extra: dict


def _cap(rng, x, y, n):
    rows = np.sort(rng.choice(len(x), min(n, len(x)), replace=False))
    return x[rows], y[rows]


def load_set(name: str, config: ClaimsConfig, p, cache: dict) -> Scaled:
    """The pool and test set of `name` (deterministic in the config; built once per `cache`)."""
    if name not in cache:
        cache[name] = _build_set(name, config, p)
    return cache[name]


def _build_set(name: str, config: ClaimsConfig, p) -> Scaled:
    test_size = config.data.test_size
    rng = np.random.default_rng(2024)
    if name == "position_angle":
        train, test = datasets.position_angle_paper(p, seed=0), datasets.position_angle_paper(p, n_targets=10, seed=1)
        f = tasks.pa_features(p)
        x, y = f.training_arrays(train)
        x_test, y_test = _cap(rng, *f.training_arrays(test), test_size)
        return Scaled(x, y, x_test, y_test, f, {"targets_m": train.meta["params"]["targets_m"]})
    if name == "angle_activation":
        grid = datasets.angle_activation_paper(p, seed=0)
        f = features.AngleActivationFeatures.for_arm(p, inputs=features.PAPER_AA_INPUTS,
                                                     excitation_scale=grid.meta["params"]["max_excitation"])
        x, y = f.training_arrays(grid, p)
        order = rng.permutation(len(x))
        test, pool = np.sort(order[:min(test_size, len(x) // 2)]), np.sort(order[min(test_size, len(x) // 2):])
        return Scaled(x[pool], y[pool], x[test], y[test], f, {})
    if name == "position_activation":
        pool = datasets.position_activation(p, n_targets=config.data.position_activation_pool, seed=1)
        test = datasets.position_activation(p, n_targets=min(test_size, 1000), seed=2)
        mean, std = pool.inputs.mean(0), pool.inputs.std(0)
        scale = lambda d: ((d.inputs - mean) / std).astype(np.float32)
        return Scaled(scale(pool), pool.targets.astype(np.float32), scale(test), test.targets.astype(np.float32),
                      None, {})
    if name == "angle_activation_working":
        r = config.refinement
        make = lambda seed, k: datasets.angle_activation_working(p, n_random=r.working_n_random // k,
                                                                 n_loop=r.working_n_loop // k, seed=seed)
        f = tasks.aa_features(p)
        x, y = f.training_arrays(make(0, 1), p)
        x_test, y_test = _cap(rng, *f.training_arrays(make(1, 2), p), test_size)
        return Scaled(x, y, x_test, y_test, f, {})
    raise ValueError(f"unknown set {name!r}")


def subsets(pool_size: int, n: int, seeds: int) -> np.ndarray:
    """(seeds, n) row indices: seed s draws n rows of the pool without replacement (its own generator)."""
    return np.stack([np.sort(np.random.default_rng([7, s, n]).choice(pool_size, n, replace=False))
                     for s in range(seeds)])


# ---------------------------------------------------------------------------------------------------------
# Statistics and the two kinds of learner
# ---------------------------------------------------------------------------------------------------------


class _Ticks(Reporter):
    def __init__(self, budget):
        self.budget = budget

    def generation(self, neat, state, info):
        self.budget.tick()


def _fitness_on(x, y):
    x, y = jnp.asarray(x), np.asarray(y)
    return lambda nets: tasks.regression_fitness(nets, x, y).fitness


def _genome_network(neat, genomes, node_capacity=None, conn_capacity=None):
    return compile_networks(Population.from_genomes(genomes, node_capacity, conn_capacity),
                            activations=neat.activations)


def run_neat(config, x, y, x_test, y_test, seed, generations, budget):
    """One NEAT run on (x, y); the controller genome (a Baldwinian run's champion refined once more) and
    {train_fitness, test_fitness, wall_s, refine_s, hidden, enabled, parameters}."""
    neat = NEAT(config)
    fitness_fn = _fitness_on(x, y)
    refinement = regression_refinement(x, y) if config.refine_every else None
    start = time.perf_counter()
    result = neat.run(fitness_fn, generations, reporters=[_Ticks(budget)], seed=seed, refinement=refinement)
    best = result.best
    if config.refine_every and config.refine_mode == "baldwinian":
        pop = result.state.population
        best = refine_genome(neat, best, refinement, fitness_fn, pop.node_capacity, pop.conn_capacity)
    wall = time.perf_counter() - start
    test = float(tasks.regression_fitness(_genome_network(neat, [best]), x_test, y_test).fitness[0])
    return best, {
        "train_fitness": float(best.fitness), "test_fitness": test, "wall_s": wall,
        "refine_s": float(sum(h.get("refine_seconds", 0.0) for h in result.history)),
        "hidden": int(best.num_hidden), "enabled": int(best.num_enabled),
        "parameters": int(best.num_enabled + best.num_hidden + config.num_outputs),
    }


def run_mlps(mlp: ClaimsMLPConfig, hidden: str, x_subsets, y_subsets, x_test, y_test, seeds):
    """The MLPs of `hidden` on every seed's subset: the vmapped result and per-seed metric lists."""
    result, wall = baselines.fit_seeds(seeds, x_subsets, y_subsets, mlp.training(hidden), mlp.validation_fraction)
    train = [float(baselines.prediction_fitness(baselines.predict(baselines.seed_params(result.params, i), xs), ys))
             for i, (xs, ys) in enumerate(zip(x_subsets, y_subsets))]
    test = baselines.prediction_fitness(baselines.predict(result.params, jnp.asarray(x_test)), y_test)
    n_in, n_out = x_subsets.shape[-1], y_subsets.shape[-1]
    return result, {"train_fitness": train, "test_fitness": [float(t) for t in test],
                    "wall_s": wall, "wall_s_per_seed": wall / len(seeds),
                    "best_step": np.asarray(result.best_step).tolist(),
                    "parameters": baselines.num_parameters(n_in, baselines.parse_hidden(hidden), n_out)}


def _summary(rows: dict) -> dict:
    """Per-seed lists -> mean / CI entries."""
    return {key: stats.finite_mean_ci(rows[key]) for key in ("train_fitness", "test_fitness")}


# ---------------------------------------------------------------------------------------------------------
# Stages
# ---------------------------------------------------------------------------------------------------------


def claims_stage(rf: RunFolder, config: ClaimsConfig, p, cache, name: str, budget) -> dict:
    data = load_set(name, config, p, cache)
    seeds = list(range(config.data.seeds))
    rows = []
    for n in sorted({min(n, len(data.x)) for n in config.data.sizes}):
        idx = subsets(len(data.x), n, len(seeds))
        x_sub, y_sub = data.x[idx], data.y[idx]
        for hidden in config.mlp.hidden:
            _, m = run_mlps(config.mlp, hidden, x_sub, y_sub, data.x_test, data.y_test, seeds)
            rows.append({"method": f"MLP {hidden}", "n": n, **m, **_summary(m)})
            rf.say(f"[claims {name}] n {n:5d} MLP {hidden:8s} train {rows[-1]['train_fitness']['mean']:.4f} "
                   f"held-out {rows[-1]['test_fitness']['mean']:.4f} +- {rows[-1]['test_fitness']['ci95']:.4f} "
                   f"({m['wall_s']:.1f} s for {len(seeds)} seeds)")
        neat_config = config.neat.config(name, data.x.shape[1], data.y.shape[1], "neat")
        runs = [run_neat(neat_config, xs, ys, data.x_test, data.y_test, config.seed + s, config.neat.generations,
                         budget)[1] for s, xs, ys in zip(seeds, x_sub, y_sub)]
        m = {key: [r[key] for r in runs] for key in runs[0]}
        m["wall_s_per_seed"] = float(np.mean(m["wall_s"]))
        m["parameters"] = float(np.mean(m["parameters"]))
        rows.append({"method": "NEAT", "n": n, **m, **_summary(m)})
        rf.say(f"[claims {name}] n {n:5d} NEAT         train {rows[-1]['train_fitness']['mean']:.4f} "
               f"held-out {rows[-1]['test_fitness']['mean']:.4f} +- {rows[-1]['test_fitness']['ci95']:.4f} "
               f"({sum(m['wall_s']):.1f} s for {len(seeds)} runs)")
    rf.metrics.setdefault("claims", {})[name] = {"pool": len(data.x), "test": len(data.x_test),
                                                 "inputs": int(data.x.shape[1]), "outputs": int(data.y.shape[1]),
                                                 "rows": rows}
    return {}


def refinement_stage(rf: RunFolder, config: ClaimsConfig, p, cache, name: str, budget) -> dict:
    r = config.refinement
    data = load_set(name, config, p, cache)
    results = {}
    for mode in r.modes:
        neat_config = config.neat.config(name, data.x.shape[1], data.y.shape[1], "neat", **r.refine_keys(mode))
        runs = []
        for s in range(r.seeds):
            genome, m = run_neat(neat_config, data.x, data.y, data.x_test, data.y_test, config.seed + s,
                                 r.generations, budget)
            save_genome(rf.file("controllers", f"{name}.{mode}.seed{s}.genome.json"), genome)
            runs.append(m)
            rf.say(f"[refinement {name}] {mode:10s} seed {s}: train {m['train_fitness']:.4f} held-out "
                   f"{m['test_fitness']:.4f}, {m['wall_s']:.1f} s (refinement {m['refine_s']:.1f} s)")
        m = {key: [run[key] for run in runs] for key in runs[0]}
        results[mode] = {**m, **_summary(m), "wall": stats.finite_mean_ci(m["wall_s"]), "refine": stats.finite_mean_ci(m["refine_s"])}
    seeds = list(range(r.seeds))
    mlps = {}
    for hidden in config.mlp.hidden:
        idx = np.stack([np.arange(len(data.x))] * len(seeds))
        result, m = run_mlps(config.mlp, hidden, data.x[idx], data.y[idx], data.x_test, data.y_test, seeds)
        mlps[hidden] = {**m, **_summary(m)}
        save_npz(rf.file("controllers", f"{name}.mlp.{hidden}.npz"),
                  **{f"layer{i}_{k}": np.asarray(a) for i, layer in enumerate(result.params)
                     for k, a in zip("wb", layer)})
        rf.say(f"[refinement {name}] MLP {hidden}: held-out {mlps[hidden]['test_fitness']['mean']:.4f}")
    rf.metrics.setdefault("refinement", {})[name] = {"neat": results, "mlp": mlps, "pool": len(data.x),
                                                     "neat_config": neat_config.to_dict()}
    return {}


def _mlp_position_angle(f, params, obs):
    mlp, p = params
    return f.decode(baselines.mlp_apply(mlp, f.encode(obs, p)))


def _mlp_angle_activation(f, params, obs, dtheta):
    mlp, p = params
    return f.decode(baselines.mlp_apply(mlp, f.encode(obs, dtheta, p)))


def _load_mlp(path):
    with np.load(path) as z:
        layers = sorted({int(k[5:].split("_")[0]) for k in z.files})
        return [(jnp.asarray(z[f"layer{i}_w"]), jnp.asarray(z[f"layer{i}_b"])) for i in layers]


def _reach_rows(traj, targets):
    """Per member of a population trajectory (T, P, n): {success_rate, median_error_m, diverged}."""
    error = np.asarray(traj.error_m, np.float64)
    finite = np.all(np.isfinite(error), axis=0)  # (P, n)
    held = np.all(np.where(np.isfinite(error[-reach_metrics.HOLD_STEPS:]), error[-reach_metrics.HOLD_STEPS:], np.inf)
                  < reach_metrics.TOLERANCE_M, axis=0)
    final = np.where(finite, error[-1], np.inf)
    return [{"success_rate": float(held[i].mean()), "median_error_m": float(np.median(final[i])),
             "diverged": int((~finite[i]).sum())} for i in range(error.shape[1])]


def _aggregate(rows):
    return {"success_rate": stats.finite_mean_ci([r["success_rate"] for r in rows]),
            "median_error_m": stats.finite_mean_ci([r["median_error_m"] for r in rows]),
            "diverged": int(sum(r["diverged"] for r in rows)), "members": rows}


def reach_stage(rf: RunFolder, config: ClaimsConfig, p, cache) -> dict:
    rc, r = config.reach, config.refinement
    pa_data = load_set("position_angle", config, p, cache)
    targets = reach_metrics.held_out_targets(p, rc.n_targets, rc.seed, exclude=np.asarray(pa_data.extra["targets_m"]))
    start = jaxarm.rest_state(p)
    run = functools.partial(control.run_reaches_population, p, start_state=start, targets=targets, steps=rc.steps,
                            epsilon_m=rc.epsilon_m)
    out = {}
    dls, classical = reference.dls_policy(p), reference.classical_policy(p)
    traj = control.run_reaches(p, dls, classical, start, targets, rc.steps, rc.epsilon_m)
    out["reference"] = reach_metrics.reach_metrics(traj, targets)["summary"]
    for name in r.sets:
        data = load_set(name, config, p, cache)
        is_pa = name == "position_angle"
        neat_config = config.neat.config(name, data.x.shape[1], data.y.shape[1], "neat")
        neat = NEAT(neat_config)
        members = [(mode, s) for mode in r.modes for s in range(r.seeds)]
        genomes = [load_genome(rf.path / "controllers" / f"{name}.{mode}.seed{s}.genome.json") for mode, s in members]
        nets = _genome_network(neat, genomes)
        policy = control.network_policy(nets, data.features, p)
        traj = run(dls if not is_pa else policy, policy if not is_pa else classical,
                   population="position_angle" if is_pa else "angle_activation")
        rows = _reach_rows(traj, targets)
        partner = "classical AA" if is_pa else "DLS PA"
        for mode in r.modes:
            out[f"{name}: NEAT {mode} + {partner}"] = _aggregate([row for (m, _), row in zip(members, rows) if m == mode])
        for hidden in config.mlp.hidden:
            params = _load_mlp(rf.path / "controllers" / f"{name}.mlp.{hidden}.npz")
            mlp_policy = control.Policy(_mlp_position_angle if is_pa else _mlp_angle_activation, data.features,
                                        (params, p), population_axes=(0, None))
            traj = run(dls if not is_pa else mlp_policy, mlp_policy if not is_pa else classical,
                       population="position_angle" if is_pa else "angle_activation")
            out[f"{name}: MLP {hidden} + {partner}"] = _aggregate(_reach_rows(traj, targets))
        for key in [k for k in out if k.startswith(name)]:
            s = out[key]
            rf.say(f"[reach] {key:55s} held {100 * s['success_rate']['mean']:5.1f} % median "
                   f"{1e3 * s['median_error_m']['mean']:7.2f} mm (diverged reaches {s['diverged']})")
    rf.metrics["reach"] = {"n_targets": rc.n_targets, "steps": rc.steps, "epsilon_m": rc.epsilon_m,
                           "hold_steps": reach_metrics.HOLD_STEPS, "tolerance_m": reach_metrics.TOLERANCE_M, "results": out}
    return {}


# ---------------------------------------------------------------------------------------------------------
# Report: markdown and figures
# ---------------------------------------------------------------------------------------------------------


def _ci(entry, scale=1.0, digits=3) -> str:
    if entry is None or entry.get("mean") is None:
        return "n/a"
    half = "" if entry.get("ci95") is None else f" ± {scale * entry['ci95']:.{digits}f}"
    return f"{scale * entry['mean']:.{digits}f}{half}"


def markdown(metrics: dict) -> str:
    lines = ["# Claims: fixed-topology MLPs vs NEAT, and gradient refinement", ""]
    for name, c in metrics.get("claims", {}).items():
        lines += [f"## {name} (pool {c['pool']}, held-out {c['test']}, {c['inputs']} -> {c['outputs']})", "",
                  "fitness 1 / (1 + NRMSE), mean ± 95 % CI over seeds", "",
                  "| n | method | parameters | training fitness | held-out fitness | wall s per seed |",
                  "|---|---|---|---|---|---|"]
        for row in sorted(c["rows"], key=lambda r: (r["n"], r["method"] == "NEAT", r["parameters"])):
            lines.append(f"| {row['n']} | {row['method']} | {row['parameters']:.0f} | {_ci(row['train_fitness'])} | "
                         f"{_ci(row['test_fitness'])} | {row['wall_s_per_seed']:.2f} |")
        lines.append("")
    for name, r in metrics.get("refinement", {}).items():
        lines += [f"## Refinement: {name} (pool {r['pool']})", "",
                  "| method | training fitness | held-out fitness | wall s per run | refinement s |", "|---|---|---|---|---|"]
        for mode, m in r["neat"].items():
            lines.append(f"| NEAT {mode} | {_ci(m['train_fitness'])} | {_ci(m['test_fitness'])} | "
                         f"{_ci(m['wall'], digits=1)} | {_ci(m['refine'], digits=1)} |")
        for hidden, m in r["mlp"].items():
            lines.append(f"| MLP {hidden} ({m['parameters']} parameters) | {_ci(m['train_fitness'])} | "
                         f"{_ci(m['test_fitness'])} | {m['wall_s_per_seed']:.1f} | |")
        lines.append("")
    if metrics.get("reach"):
        rc = metrics["reach"]
        lines += [f"## Closed-loop reaching ({rc['n_targets']} held-out targets, {rc['steps']} steps, held = below "
                  f"{1e3 * rc['tolerance_m']:.0f} mm over the last {rc['hold_steps']} steps)", "",
                  "per controller: the held rate and the median final error over the targets; mean ± 95 % CI "
                  "over the seeds' controllers", "",
                  "| controller | held % | median final error mm | diverged reaches |", "|---|---|---|---|"]
        for key, s in rc["results"].items():
            if key == "reference":
                lines.append(f"| reference (DLS + classical) | {100 * s['success_rate']:.1f} | "
                             f"{1e3 * s['median_error_m']:.2f} | 0 |")
            else:
                lines.append(f"| {key} | {_ci(s['success_rate'], 100, 1)} | {_ci(s['median_error_m'], 1e3, 2)} | "
                             f"{s['diverged']} |")
        lines.append("")
    return "\n".join(lines)


def draw(rf: RunFolder, metrics: dict) -> list:
    paths = []
    claims = metrics.get("claims", {})
    if claims:
        figure = Figure(figsize=(5 * len(claims), 4))
        for k, (name, c) in enumerate(claims.items()):
            ax = figure.add_subplot(1, len(claims), k + 1)
            for method in dict.fromkeys(r["method"] for r in c["rows"]):
                rows = sorted((r for r in c["rows"] if r["method"] == method), key=lambda r: r["n"])
                mean = [r["test_fitness"]["mean"] for r in rows]
                ci = [r["test_fitness"]["ci95"] or 0.0 for r in rows]
                ax.errorbar([r["n"] for r in rows], mean, yerr=ci, marker="o", capsize=3, label=method,
                            lw=2.5 if method == "NEAT" else 1.2)
            ax.set_xscale("log")
            ax.set_xlabel("training samples")
            ax.set_ylabel("held-out fitness 1 / (1 + NRMSE)")
            ax.set_title(name)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
        paths.append(save_png(figure, rf.file("figures", "claims_heldout.png")))
    refinement = metrics.get("refinement", {})
    if refinement:
        figure = Figure(figsize=(5 * len(refinement), 4))
        for k, (name, r) in enumerate(refinement.items()):
            ax = figure.add_subplot(1, len(refinement), k + 1)
            labels = [f"NEAT {m}" for m in r["neat"]] + [f"MLP {h}" for h in r["mlp"]]
            entries = list(r["neat"].values()) + list(r["mlp"].values())
            ax.bar(labels, [e["test_fitness"]["mean"] for e in entries],
                   yerr=[e["test_fitness"]["ci95"] or 0.0 for e in entries], capsize=3)
            ax.set_ylabel("held-out fitness")
            ax.set_title(f"refinement: {name}")
            ax.tick_params(axis="x", rotation=30)
        paths.append(save_png(figure, rf.file("figures", "refinement.png")))
    return paths


def run_claims(rf: RunFolder, config: ClaimsConfig, budget) -> None:
    """The "claims" experiment: every stage, in order (module docstring)."""
    p = arm_params(config)
    cache = {}
    for name in config.data.sets:
        rf.stage(f"claims.{name}", lambda name=name: claims_stage(rf, config, p, cache, name, budget))
    if config.refinement.enabled:
        for name in config.refinement.sets:
            rf.stage(f"refinement.{name}", lambda name=name: refinement_stage(rf, config, p, cache, name, budget))
    if config.reach.enabled:
        rf.stage("reach", lambda: reach_stage(rf, config, p, cache))
    text = markdown(rf.metrics)
    write_atomically(rf.file("claims.md"), text.encode())
    rf.metrics["figures"] = [rf.relative(path) for path in draw(rf, rf.metrics)]
    rf.metrics["claims_md"] = "claims.md"
    rf.save()
    rf.say(text)

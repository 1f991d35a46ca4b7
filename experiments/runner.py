"""Run orchestration: one experiment writes one folder, stage by stage, and resumes where it stopped.

A run is a list of named stages (build a dataset, one NEAT training stage of a controller, the evaluation,
the figures). Each stage writes its files atomically and is then marked done in `metrics.json`, with its
wall time; `--resume` skips the stages that are done and continues a half-finished NEAT stage from its last
checkpoint. Later stages always read what earlier ones wrote from the folder (datasets, genomes, feature
scalings, NEAT states), so a resumed run computes from exactly the same inputs as an uninterrupted one and
ends with the same genomes and metrics, bit for bit (only wall times differ).

Run folder (kind "reach"):

    config.toml                 the config file as given
    config.json                 the config as run (defaults filled, --seed / --set applied)
    metrics.json                progress and results (schema in the README's experiments section)
    log.txt                     every progress line printed
    datasets/NAME.npz, .json    training sets (`experiments.datasets.Dataset.save`: arrays + parameters)
    checkpoints/CONTROLLER.STAGE.npz      NEAT state (`jaxneat.save_checkpoint`), every few generations
    controllers/CONTROLLER.genome.json    the evolved network (best genome of the last stage)
    controllers/CONTROLLER.STAGE.genome.json   best genome of each stage
    controllers/CONTROLLER.features.json  its input/output scaling (`experiments.features`)
    controllers/CONTROLLER.history.json   one entry per generation (fitness, sizes, times, components)
    evaluation/COMBINATION.npz  hand-target error (T, n) and hand speed of every held-out reach
    figures/*.png

NEAT training stages: a controller's schedule is a list of fitness stages (e.g. regression on its dataset,
then closed-loop reaching); the population carries over from stage to stage. When the fitness changes,
the species' stagnation records and the best genome start afresh (`restart_fitness`), since fitness values
of different stages are not comparable; the controller is the best genome of its last stage.
"""

from __future__ import annotations

import dataclasses
import json
import math
import pathlib
import shlex
import tempfile
import time
from collections.abc import Callable

import numpy as np

from experiments import config as config_schema
from jaxneat.genome_io import save_npz, write_atomically
from jaxneat.report import counted

FORMAT = "experiments-metrics"
VERSION = 1
CONFIG_FILE, CONFIG_AS_RUN, METRICS, LOG = "config.toml", "config.json", "metrics.json", "log.txt"
PROGRESS_WIDTH = 110  # printed progress lines stay narrower than this (a terminal does not wrap them); log.txt has more


class RunError(ValueError):
    """A run folder or a request about one that cannot be used (the message says why)."""


class Interrupted(RuntimeError):
    """Raised by a run stopped on purpose (`stop_after_generations`, for tests of resuming)."""


class Stopped(Exception):
    """A run stopped by the user (Ctrl-C, a KeyboardInterrupt): the message says where ("in stage NAME", with
    the NEAT generation whose state the stage's checkpoint now holds), for continuing with --resume."""


# ---------------------------------------------------------------------------------------------------------
# The run folder
# ---------------------------------------------------------------------------------------------------------


def _json_safe(value):
    """`value` with NaN / inf replaced by None (metrics.json is strict JSON)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    if isinstance(value, np.generic):
        return _json_safe(value.item())
    return value


def write_json(path, value) -> None:
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomically(path, (json.dumps(_json_safe(value), indent=1, allow_nan=False) + "\n").encode())


def read_json(path):
    """The JSON value of a run-folder file; a RunError naming the file if it is not valid JSON (truncated)."""
    try:
        with open(path, encoding="utf-8") as f:
            return json.load(f)
    except ValueError as error:  # json.JSONDecodeError and UnicodeDecodeError
        raise RunError(f"{path}: not valid JSON ({error}); the file is damaged or not a run's") from None


def load_metrics(folder) -> dict:
    """metrics.json of a run folder, checked to be one (a RunError says why not)."""
    path = pathlib.Path(folder) / METRICS
    if not path.is_file():
        raise RunError(f"{folder}: no {METRICS} (not a run folder)")
    metrics = read_json(path)
    if not isinstance(metrics, dict) or metrics.get("format") != FORMAT:
        raise RunError(f"{path}: not the metrics of a run (no \"format\": \"{FORMAT}\")")
    return metrics


def _file_above(path: pathlib.Path) -> pathlib.Path | None:
    """The nearest existing folder above `path` if it is a file instead (so nothing can be created below it)."""
    existing = next(parent for parent in path.absolute().parents if parent.exists())
    return None if existing.is_dir() else existing


def check_writable(path, what: str) -> None:
    """A RunError naming `what` and `path` unless a file can be written at `path` (its folder is created if
    missing): for checking an output before the work that produces it."""
    path = pathlib.Path(path)
    if path.is_dir():
        raise RunError(f"{what} {path}: is a folder, not a file")
    if (blocking := _file_above(path)) is not None:
        raise RunError(f"{what} {path}: {blocking} is a file, not a folder")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp"):
            pass
    except OSError as error:
        raise RunError(f"{what} {path}: cannot write there ({error.strerror})") from None


class RunFolder:
    """The files of one run: paths, metrics.json (progress and results) and the progress log."""

    def __init__(self, path, echo: Callable[[str], None] = print):
        self.path = pathlib.Path(path)
        self.echo = echo
        self.metrics = load_metrics(self.path) if (self.path / METRICS).exists() else None

    def file(self, *parts) -> pathlib.Path:
        path = self.path.joinpath(*parts)
        path.parent.mkdir(parents=True, exist_ok=True)
        return path

    def relative(self, path) -> str:
        return str(pathlib.Path(path).relative_to(self.path))

    def say(self, line: str, detail: str | None = None) -> None:
        """Print a progress line (short: under PROGRESS_WIDTH characters) and append it to log.txt, or in its
        place `detail`, the same line with every number."""
        self.echo(line)
        self.log(line if detail is None else detail)

    def log(self, line: str) -> None:
        """Append a line to log.txt only."""
        with open(self.file(LOG), "a") as f:
            f.write(line + "\n")

    def save(self) -> None:
        self.metrics["wall_s"] = sum(s["wall_s"] for s in self.metrics["stages"].values())
        write_json(self.path / METRICS, self.metrics)

    def done(self, stage: str) -> bool:
        return stage in self.metrics["stages"]

    def stage(self, name: str, work: Callable[[], dict | None]) -> None:
        """Run `work` unless stage `name` is done; record its wall time (and what it returns) as done."""
        if self.done(name):
            self.say(f"stage {name}: done before, skipped")
            return
        start = time.perf_counter()
        try:
            extra = work() or {}
        except KeyboardInterrupt:
            raise Stopped(f"in stage {name}") from None
        wall = time.perf_counter() - start + extra.pop("previous_wall_s", 0.0)
        self.metrics["stages"][name] = {"wall_s": wall, **extra}
        self.save()
        self.say(f"stage {name}: {wall:.1f} s")


def config_as_run(folder) -> object:
    """The validated config a run folder was run with (``RunError`` for a folder that is not a run)."""
    if not (pathlib.Path(folder) / CONFIG_AS_RUN).exists():
        raise RunError(f"{folder}: no {CONFIG_AS_RUN} (not a run folder)")
    return config_schema.parse(read_json(pathlib.Path(folder) / CONFIG_AS_RUN))


def recorded_overrides(folder) -> list[str]:
    """The --seed / --set assignments ("dotted.key=value") a run folder was started with."""
    if not (pathlib.Path(folder) / METRICS).exists():
        raise RunError(f"--resume: {folder} holds no run (no {METRICS})")
    overrides = load_metrics(folder).get("overrides")
    if not isinstance(overrides, list) or not all(isinstance(o, str) for o in overrides):
        raise RunError(f"{pathlib.Path(folder) / METRICS}: overrides: expected a list of strings, got {overrides!r}")
    return overrides


def prepare(folder, config, *, config_name: str, source: str, source_text: str, assignments=(),
            resume: bool = False) -> pathlib.Path:
    """Create a new run folder (config.toml, config.json, metrics.json, which records `assignments`, the
    --seed / --set overrides), or check that `folder` holds a run of the same config to resume. Returns its
    path."""
    folder = pathlib.Path(folder)
    as_run = config_schema.to_dict(config)
    if resume:
        if not (folder / CONFIG_AS_RUN).exists() or not (folder / METRICS).exists():
            raise RunError(f"--resume: {folder} holds no run (no {CONFIG_AS_RUN} / {METRICS})")
        saved = read_json(folder / CONFIG_AS_RUN)
        changed = config_schema.differences(saved, json.loads(json.dumps(as_run)))
        if changed:
            raise RunError(f"--resume: the config differs from the one {folder} was run with, at: "
                             f"{', '.join(changed[:8])}{' ...' if len(changed) > 8 else ''}")
        return folder
    if folder.exists() and not folder.is_dir():
        raise RunError(f"{folder}: is a file, not a run folder")
    if (blocking := _file_above(folder)) is not None:
        raise RunError(f"{folder}: cannot create the run folder there ({blocking} is a file, not a folder)")
    if folder.exists() and any(folder.iterdir()):
        raise RunError(f"{folder} exists and is not empty: pass --resume to continue that run, or --out "
                              "for another folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        write_atomically(folder / CONFIG_FILE, source_text.encode())
        write_json(folder / CONFIG_AS_RUN, as_run)
        write_json(folder / METRICS, {
            "format": FORMAT, "version": VERSION, "experiment": config.experiment, "config_name": config_name,
            "description": config.description, "source": source, "overrides": list(assignments),
            "seed": config.seed, "complete": False, "stages": {}, "wall_s": 0.0,
        })
    except OSError as error:  # an unwritable place, or a path below a regular file
        raise RunError(f"{folder}: cannot create the run folder there ({error.strerror})") from None
    return folder


def run(folder, *, echo: Callable[[str], None] = print, stop_after_generations: int | None = None) -> dict:
    """Run (or continue) the experiment of a prepared folder; returns its metrics.

    stop_after_generations: raise `Interrupted` once this many NEAT generations have run in this call (right
    after that generation, as a kill would; for testing resumption).
    """
    rf = RunFolder(folder, echo)
    config = config_as_run(folder)
    rf.say(f"run {rf.metrics['config_name']} ({config.experiment}) in {rf.path}")
    budget = _Budget(stop_after_generations)
    start = time.perf_counter()
    try:
        config_schema.runner(config.experiment)(rf, config, budget)
    except (KeyboardInterrupt, Stopped) as stop:
        where = str(stop) if isinstance(stop, Stopped) else "between stages"
        rf.log(f"stopped by the user {where}")
        raise Stopped(where) from None
    rf.metrics["complete"] = True
    rf.save()
    rf.say(f"done in {time.perf_counter() - start:.1f} s (all stages, all sessions: {rf.metrics['wall_s']:.1f} s)")
    rf.say(f"results: {rf.path / METRICS} (every progress line in full: {rf.path / LOG})")
    rf.say(f"to look at them: python -m experiments show {shlex.quote(str(rf.path))}")
    return rf.metrics


class _Budget:
    """Counts generations for `stop_after_generations`."""

    def __init__(self, limit):
        self.limit, self.count = limit, 0

    def tick(self):
        self.count += 1
        if self.limit is not None and self.count >= self.limit:
            raise Interrupted(f"stopped after {self.count} generations (stop_after_generations)")


# ---------------------------------------------------------------------------------------------------------
# NEAT training stages
# ---------------------------------------------------------------------------------------------------------


def restart_fitness(state):
    """`state` with the species' stagnation records and the best genome cleared, for a new fitness function
    (the species' best fitness under the old one would mark every species stagnant, and the old best genome
    would outrank every new one)."""
    species = dataclasses.replace(state.species, best_fitness=np.full(state.species.count, -np.inf),
                                  last_improved=np.full(state.species.count, state.generation, np.int64))
    return dataclasses.replace(state, species=species, best_genome=None)


def _champion_components(fitness, components) -> dict:
    score = np.where(np.isfinite(fitness), fitness, -np.inf)
    champion = int(np.argmax(score))
    return {k: float(np.asarray(v)[champion]) for k, v in components.items()}


def stage_key(index: int, stage) -> str:
    return f"{index}_{stage.fitness}"


def train(rf: RunFolder, name: str, neat_config, stages, make_task, seed: int, checkpoint_every: int, budget):
    """Evolve controller `name` through its `stages` (run-folder stages `train.NAME.I_FITNESS`); returns the
    best genome of the last stage. make_task(stage) -> a callable fitness with a `components` attribute."""
    from jaxneat import NEAT, load_checkpoint, save_checkpoint, save_genome
    from jaxneat.report import format_info

    neat = NEAT(neat_config)
    previous = None
    for index, stage in enumerate(stages):
        key = stage_key(index, stage)
        checkpoint = rf.file("checkpoints", f"{name}.{key}.npz")

        def work(stage=stage, key=key, checkpoint=checkpoint, previous=previous):
            if checkpoint.exists():
                state = load_checkpoint(checkpoint)
                rf.say(f"[{name} {key}] resumed from {rf.relative(checkpoint)} at generation {state.generation}")
            elif previous is None:
                state = neat.init(seed)
            else:
                state = restart_fitness(load_checkpoint(previous))
            task = make_task(stage)
            entries = lambda s: [h for h in s.history if h.get("stage") == f"{name}.{key}"]
            previous_wall = sum(h["wall_s"] for h in entries(state))
            done = lambda s: len(entries(s)) >= stage.generations or (
                stage.fitness_threshold is not None and entries(s)
                and entries(s)[-1]["best_fitness"] >= stage.fitness_threshold)
            first_generation = state.generation
            try:
                while not done(state):
                    start = time.perf_counter()
                    nets = neat.networks(state)  # from the population alone: the same after a resume
                    fitness = np.asarray(task(nets))
                    told, info = neat.tell(state, fitness, eval_seconds=time.perf_counter() - start)
                    entry = {**info, "stage": f"{name}.{key}",
                             "components": _champion_components(fitness, task.components),
                             "wall_s": time.perf_counter() - start}
                    parts = " ".join(f"{k} {v:.4g}" for k, v in entry["components"].items())
                    rf.say(generation_line(f"[{name} {key}]", info),
                           f"[{name} {key}] {format_info(info)} | champion {parts}")
                    # one assignment, after the line: a Ctrl-C anywhere leaves `state` a whole generation's
                    # (saved below), and a generation printed but not in it is run again by --resume
                    state = dataclasses.replace(told, history=told.history[:-1] + (entry,))
                    if done(state) or len(entries(state)) % checkpoint_every == 0:
                        save_checkpoint(checkpoint, state)
                    budget.tick()
            except KeyboardInterrupt:
                if state.generation > first_generation:
                    save_checkpoint(checkpoint, state)
                saved = f", saved in {rf.relative(checkpoint)}" if checkpoint.exists() else ""
                raise Stopped(f"in stage train.{name}.{key} at generation {state.generation} ({len(entries(state))} "
                              f"of its {stage.generations} done{saved})") from None
            best = neat.best(state)
            recurrent = not neat_config.feed_forward
            save_genome(rf.file("controllers", f"{name}.{key}.genome.json"), best, recurrent)
            save_genome(rf.file("controllers", f"{name}.genome.json"), best, recurrent)
            own = entries(state)
            write_json(rf.file("controllers", f"{name}.history.json"), [_history_row(h) for h in state.history])
            return {"previous_wall_s": previous_wall, "generations": len(own)}  # earlier sessions count too

        rf.stage(f"train.{name}.{key}", work)
        previous = checkpoint
    return previous


def generation_line(prefix: str, info: dict) -> str:
    """The printed line of a NEAT generation (`NEAT.tell`'s info): the numbers to follow a run by; the log has
    them all (`jaxneat.report.format_info`)."""
    nonfinite = f" | {info['nonfinite_fitness']} non-finite" if info["nonfinite_fitness"] else ""
    return (f"{prefix} gen {info['generation']:3d} | best {info['best_fitness']:.4f} | mean {info['mean_fitness']:.4f} "
            f"| species {info['num_species']} | hidden {info['mean_hidden_nodes']:.2f}{nonfinite}")


def _history_row(entry: dict) -> dict:
    keep = ("generation", "stage", "best_fitness", "mean_fitness", "num_species", "mean_hidden_nodes",
            "mean_enabled_connections", "best_hidden_nodes", "best_enabled_connections", "nonfinite_fitness",
            "eval_seconds", "reproduction_seconds", "wall_s", "components")
    return {k: entry[k] for k in keep if k in entry}


# ---------------------------------------------------------------------------------------------------------
# Kind "reach": datasets -> Position-Angle net -> Angle-Activation net(s) -> closed-loop reaching -> figures
# ---------------------------------------------------------------------------------------------------------

_BUILDERS = {"position_angle": "position_angle_paper", "angle_activation_working": "angle_activation_working",
             "angle_activation_paper": "angle_activation_paper", "closed_loop_reaches": "closed_loop_reaches"}
# the training set of each controller's regression stages
_REGRESSION_SET = {"position_angle": "position_angle", "position_angle_paper": "position_angle",
                   "angle_activation_working": "angle_activation_working",
                   "angle_activation_paper": "angle_activation_paper"}


def arm_params(config):
    import jaxarm

    return jaxarm.default_params(integrator=config.arm.integrator,
                                 reference_fiber_length=config.arm.reference_fiber_length)


def controllers(config) -> list[tuple[str, object, int]]:
    """(name, controller config, NEAT seed) of every controller the run trains, in training order."""
    return [(name, c, config.seed + config_schema.CONTROLLERS[name]) for name, c in config.trained_controllers().items()]


def needed_datasets(config) -> list[str]:
    """The training sets the stages use: each controller's regression set, the closed-loop reaches."""
    names = []
    for name, controller, _ in controllers(config):
        for stage in controller.stages:
            needed = _REGRESSION_SET[name] if stage.fitness == "regression" else "closed_loop_reaches"
            if needed not in names:
                names.append(needed)
    return names


def build_dataset(name: str, config, p):
    from experiments import datasets, features

    params = dataclasses.asdict(getattr(config.datasets, name))
    if name == "angle_activation_paper":  # the blocks the paper controller's inputs are computed from
        inputs = config.controllers.angle_activation_paper.features.inputs
        needed = {source for block in inputs for source in features.DERIVED_BLOCKS.get(block, (block,))}
        params["input_blocks"] = tuple(b for b in features.AA_INPUT_BLOCKS if b in needed)
    return getattr(datasets, _BUILDERS[name])(p, **params)


def make_features(name: str, config, p):
    """The input/output scaling of controller `name` (`experiments.features`) for the arm `p`."""
    from experiments import datasets, features

    f = getattr(config.controllers, name).features
    if isinstance(f, config_schema.PositionAngleFeaturesConfig):
        return features.PositionAngleFeatures.for_arm(p, f.max_step_deg, f.target_scale_m, f.target_transform,
                                                      f.target_frames)
    if f.excitation_scale == "inertial":
        scale = features.inertial_excitation_scale(p, f.inertial_acceleration_rad_s2)
    elif f.excitation_scale == "calibrated":
        scale = datasets.calibrate_max_excitation(p, f.max_step_deg)
    else:
        scale = 1.0
    return features.AngleActivationFeatures.for_arm(p, f.inputs, scale, f.max_step_deg, f.omega_scale_rad_s,
                                                    f.fiber_length_range, f.fiber_velocity_scale,
                                                    f.fiber_length_change_scale)


def save_features(path, features) -> None:
    from experiments.features import to_dict

    write_json(path, to_dict(features))


def load_features(path):
    from experiments.features import from_dict

    return from_dict(read_json(path))


def single_network(genome, neat_config):
    """The compiled network of one genome without the population axis: `jaxneat.network.Networks`, or
    `jaxneat.recurrent.RecurrentNetworks` for a recurrent config."""
    from jaxneat import NEAT, genome_network

    return genome_network(genome, NEAT(neat_config).activations, recurrent=not neat_config.feed_forward)


def controller_files(folder, name: str) -> tuple[pathlib.Path, pathlib.Path]:
    folder = pathlib.Path(folder)
    return folder / "controllers" / f"{name}.genome.json", folder / "controllers" / f"{name}.features.json"


def policy(folder, config, p, source: str):
    """The policy stage `source` (dls, classical, neat_pa, neat_aa_working, neat_aa_paper) of a run."""
    from experiments import control, reference
    from jaxneat import load_genome

    if source == "dls":
        d = config.datasets.position_angle
        return reference.dls_policy(p, math.radians(d.max_step_deg), d.damping_m)
    if source == "classical":
        return reference.classical_policy(p)
    name = config_schema.SOURCE_CONTROLLERS[source]
    genome_path, features_path = controller_files(folder, name)
    if not genome_path.exists() or not features_path.exists():
        raise RunError(f"{source}: the run in {folder} has no trained {name} controller ({genome_path})")
    controller = getattr(config.controllers, name)
    net = single_network(load_genome(genome_path), controller.neat_config(f"controllers.{name}"))
    return control.network_policy(net, load_features(features_path), p)


def _dataset(rf: RunFolder, name: str):
    from experiments.datasets import Dataset

    return Dataset.load(rf.path / "datasets" / name)


def make_task(rf: RunFolder, config, p, name: str, features, stage):
    """The NEAT fitness of one training stage of controller `name` (`experiments.tasks`)."""
    from experiments import tasks

    if stage.fitness == "regression":
        dataset = _dataset(rf, _REGRESSION_SET[name])
        weights = tasks.near_target_weights(dataset, boost=stage.near_target_boost) if stage.near_target_boost else None
        return tasks.RegressionTask(dataset, features, weights=weights, chunk_size=stage.chunk_size, p=p)
    position_angle = policy(rf.path, config, p, "dls" if stage.position_angle == "dls" else "neat_pa")
    return tasks.ClosedLoopTask.from_dataset(p, position_angle, features, _dataset(rf, "closed_loop_reaches"),
                                             steps=stage.steps, epsilon_m=stage.epsilon_m,
                                             hold_steps=stage.hold_steps, tolerance_m=stage.tolerance_m,
                                             cap_m=stage.cap_m)


def controller_metrics(rf: RunFolder, name: str, controller) -> dict:
    """Training results of controller `name`, from its files (so the same after a resume)."""
    from jaxneat import load_genome

    history = read_json(rf.path / "controllers" / f"{name}.history.json")
    genome = load_genome(controller_files(rf.path, name)[0])
    stages = []
    for index, stage in enumerate(controller.stages):
        key = stage_key(index, stage)
        rows = [h for h in history if h["stage"] == f"{name}.{key}"]
        best = max(range(len(rows)), key=lambda i: rows[i]["best_fitness"] if rows[i]["best_fitness"] is not None
                   else -math.inf)
        stages.append({
            "name": key, "fitness": stage.fitness, "generations": len(rows),
            "best_fitness": rows[best]["best_fitness"], "best_generation": rows[best]["generation"],
            "components": rows[best]["components"],
            "wall_s": rf.metrics["stages"][f"train.{name}.{key}"]["wall_s"],
            "eval_s": sum(h["eval_seconds"] for h in rows), "reproduction_s": sum(h["reproduction_seconds"] for h in rows),
        })
    neat_config = controller.neat_config(f"controllers.{name}")
    return {
        "best_fitness": genome.fitness, "fitness": controller.stages[-1].fitness,
        "generations": sum(s["generations"] for s in stages), "pop_size": neat_config.pop_size,
        "num_inputs": neat_config.num_inputs, "num_outputs": neat_config.num_outputs,
        "hidden_nodes": genome.num_hidden, "enabled_connections": genome.num_enabled,
        "train_wall_s": sum(s["wall_s"] for s in stages), "eval_s": sum(s["eval_s"] for s in stages),
        "reproduction_s": sum(s["reproduction_s"] for s in stages),
        "genome": rf.relative(controller_files(rf.path, name)[0]), "stages": stages,
    }


def evaluation_targets(rf: RunFolder, config, p):
    """(held-out targets (n, 2), start postures (k, 3)): targets at least min_distance_m from every training
    target (the Position-Angle set's and the closed-loop reaches')."""
    from experiments import reach_metrics

    ev = config.evaluation
    exclude = [np.asarray(_dataset(rf, "position_angle").meta["params"]["targets_m"], np.float64).reshape(-1, 2)]
    if (rf.path / "datasets" / "closed_loop_reaches.npz").exists():
        exclude.append(np.asarray(_dataset(rf, "closed_loop_reaches").targets, np.float64))
    targets = reach_metrics.held_out_targets(p, ev.n_targets, ev.seed, np.concatenate(exclude), ev.min_distance_m,
                                     ev.range_fraction)
    starts = reach_metrics.start_postures(p, ev.n_starts, ev.starts_seed, ev.range_fraction)
    return np.asarray(targets), np.asarray(starts)


def figure_target(p, config):
    """The target of Figs. 8-10: the hand at the reference posture plus figures.target_offset_m."""
    import jaxarm

    return np.asarray(jaxarm.endpoint(p, p.reference_posture_rad), np.float64) + np.asarray(config.figures.target_offset_m)


def evaluate(rf: RunFolder, config, p) -> dict:
    """Closed-loop reaching of every combination from every start posture to every held-out target. The reach
    of Figs. 8-10 (from rest at the reference posture) runs in the same batch, as its last reach, so that it
    needs no compilation of its own; it is saved with the errors but counts in no metric."""
    import jax.numpy as jnp

    import jaxarm
    from experiments import control, reach_metrics

    ev = config.evaluation
    targets, starts = evaluation_targets(rf, config, p)
    n = len(targets)
    all_targets = np.concatenate([np.tile(targets, (len(starts), 1)), figure_target(p, config)[None]])
    theta = np.concatenate([np.repeat(starts, n, axis=0), np.asarray(p.reference_posture_rad)[None]])
    start = jaxarm.ArmState(jnp.asarray(theta, p.dtype), jnp.zeros((len(theta), 3), p.dtype),
                            jnp.zeros((len(theta), 9), p.dtype))
    held_out = slice(0, len(all_targets) - 1)
    results = {}
    for combination in ev.combinations:
        begin = time.perf_counter()
        pa, aa = config_schema.combination_parts(combination)
        traj = control.run_reaches(p, policy(rf.path, config, p, pa), policy(rf.path, config, p, aa), start,
                                   jnp.asarray(all_targets, p.dtype), ev.steps, ev.epsilon_m)
        traj = type(traj)(*(np.asarray(field) for field in traj))
        figure_reach = type(traj)(*(field[:, -1] for field in traj))
        traj = type(traj)(*(field[:, held_out] for field in traj))
        save_npz(rf.file("evaluation", f"{combination}.npz"), error_m=traj.error_m, speed_mps=traj.speed_mps,
                  figure_theta=np.concatenate([theta[-1:], figure_reach.theta]),
                  figure_activation=np.concatenate([np.zeros((1, 9)), figure_reach.activation]))
        try:
            metrics = reach_metrics.reach_metrics(traj, all_targets[held_out], ev.hold_steps, ev.tolerance_m)
            diagnostics = reach_metrics.reach_diagnostics(traj, all_targets[held_out], ev.hold_steps, ev.tolerance_m)
        except ValueError as error:  # a diverged simulation: reported, the other combinations still run
            results[combination] = {"error": str(error), "wall_s": time.perf_counter() - begin}
            rf.say(f"[evaluate] {combination}: {error}")
            continue
        for row, k in zip(metrics["targets"], np.repeat(np.arange(len(starts)), n)):
            row["start"] = int(k)
        results[combination] = {"summary": metrics["summary"], "diagnostics": diagnostics,
                                "targets": metrics["targets"], "wall_s": time.perf_counter() - begin}
        s = metrics["summary"]
        rf.say(f"[evaluate] {combination}: held {100 * s['success_rate']:.1f} %, median {1e3 * s['median_error_m']:.2f} "
               f"mm, p95 {1e3 * s['p95_error_m']:.2f} mm", f"[evaluate] {combination}: {_summary_line(results[combination])}")
    rf.metrics["evaluation"] = {
        "n_targets": n, "n_starts": len(starts), "n_reaches": n * len(starts), "steps": ev.steps,
        "hold_steps": ev.hold_steps, "tolerance_m": ev.tolerance_m, "epsilon_m": ev.epsilon_m,
        "targets_m": targets.tolist(), "start_postures_rad": starts.tolist(),
    }
    rf.metrics["reach"] = results
    return {}


def _summary_line(result: dict) -> str:
    if "error" in result:
        return result["error"]
    s, d = result["summary"], result["diagnostics"]
    steps = "-" if d["median_steps_to_1cm"] is None else f"{d['median_steps_to_1cm']:.0f}"
    return (f"held {100 * s['success_rate']:.1f} %, median {1e3 * s['median_error_m']:.2f} mm, mean "
            f"{1e3 * s['mean_error_m']:.2f} mm, p95 {1e3 * s['p95_error_m']:.2f} mm, at last step "
            f"{100 * d['final_success_rate']:.1f} %, min error {1e3 * d['median_min_error_m']:.2f} mm, steps to "
            f"1 cm {steps}, end speed {1e3 * d['median_final_speed_mps']:.1f} mm/s (n = {s['n']})")


def reach_table(metrics: dict) -> str:
    """The reach summary of every combination as a text table."""
    lines = [f"{'combination':26s} {'held %':>7s} {'last %':>7s} {'median mm':>10s} {'mean mm':>8s} {'p95 mm':>8s} "
             f"{'min mm':>7s} {'steps 1cm':>9s} {'end mm/s':>8s} {'n':>5s}"]
    for combination, result in metrics.get("reach", {}).items():
        if "error" in result:
            lines.append(f"{combination:26s} {result['error']}")
            continue
        s, d = result["summary"], result["diagnostics"]
        steps = "-" if d["median_steps_to_1cm"] is None else f"{d['median_steps_to_1cm']:.0f}"
        lines.append(f"{combination:26s} {100 * s['success_rate']:7.1f} {100 * d['final_success_rate']:7.1f} "
                     f"{1e3 * s['median_error_m']:10.2f} {1e3 * s['mean_error_m']:8.2f} {1e3 * s['p95_error_m']:8.2f} "
                     f"{1e3 * d['median_min_error_m']:7.2f} {steps:>9s} {1e3 * d['median_final_speed_mps']:8.1f} "
                     f"{s['n']:5d}")
    return "\n".join(lines)


def draw_figures(rf: RunFolder, config, p) -> dict:
    from experiments import figures
    from jaxneat import load_genome

    out = rf.path / "figures"
    paths = []
    variants = [c for c in config.evaluation.combinations
                if all(config_schema.SOURCE_CONTROLLERS[part] for part in config_schema.combination_parts(c))]
    if variants:
        tracks = []
        for combination in variants:
            with np.load(rf.path / "evaluation" / f"{combination}.npz") as saved:
                tracks.append((combination, saved["figure_theta"], saved["figure_activation"]))
        paths += figures.reach_sequence(p, tracks, figure_target(p, config), config.figures.partial_steps, out)
    else:
        rf.say("[figures] Figs. 8-10 show the combinations of two evolved networks; evaluation.combinations has "
               "none: skipped")
    trained = [name for name, _, _ in controllers(config)]
    histories = {name: read_json(rf.path / "controllers" / f"{name}.history.json") for name in trained}
    paths.append(figures.fitness_curves(histories, out / "fitness_curves.png"))
    for name in trained:
        genome_path, features_path = controller_files(rf.path, name)
        paths.append(figures.network(load_genome(genome_path), load_features(features_path),
                                     out / f"network_{name}.png", name.replace("_", " ")))
    errors = {}
    for combination, result in rf.metrics["reach"].items():
        if "error" not in result:
            with np.load(rf.path / "evaluation" / f"{combination}.npz") as saved:
                errors[combination] = saved["error_m"]
    if errors:
        paths.append(figures.reach_errors(errors, rf.metrics["reach"], config.evaluation.tolerance_m,
                                          out / "reach_errors.png"))
    rf.metrics["figures"] = [rf.relative(path) for path in paths]
    return {}


def run_reach(rf: RunFolder, config, budget) -> None:
    """The "reach" experiment: every stage, in order (module docstring)."""
    p = arm_params(config)
    rf.metrics.setdefault("datasets", {})
    rf.metrics.setdefault("controllers", {})
    if skipped := config.skipped_controllers():
        rf.say(f"[train] not trained: {', '.join(skipped)} (enabled, but no combination in evaluation.combinations "
               "uses it)")
    for name in needed_datasets(config):
        def work(name=name):
            dataset = build_dataset(name, config, p)
            npz, _ = dataset.save(rf.file("datasets", name))
            rf.metrics["datasets"][name] = {"kind": dataset.meta["kind"], "num_samples": dataset.size,
                                            "input_blocks": dataset.meta["input_blocks"],
                                            "output_block": dataset.meta["output_block"],
                                            "path": rf.relative(npz)}
            return {}

        rf.stage(f"datasets.{name}", work)
    for name, controller, seed in controllers(config):
        genome_path, features_path = controller_files(rf.path, name)
        if not features_path.exists():
            save_features(rf.file("controllers", features_path.name), make_features(name, config, p))
        features = load_features(features_path)
        train(rf, name, controller.neat_config(f"controllers.{name}"), controller.stages,
              lambda stage, name=name, features=features: make_task(rf, config, p, name, features, stage),
              seed, config.run.checkpoint_every, budget)
        rf.metrics["controllers"][name] = controller_metrics(rf, name, controller)
        rf.save()
    rf.stage("evaluate", lambda: evaluate(rf, config, p))
    if config.figures.enabled:
        rf.stage("figures", lambda: draw_figures(rf, config, p))
    rf.say("reach on held-out targets (held = below tolerance for the last hold_steps steps):\n"
           + reach_table(rf.metrics))
    for path in rf.metrics.get("figures", []):
        rf.say(str(rf.path / path))


# ---------------------------------------------------------------------------------------------------------
# `reach` and `show` on a finished run
# ---------------------------------------------------------------------------------------------------------


def reach_targets(folder, targets, steps: int | None = None, combination: str = "neat_pa+neat_aa_working") -> dict:
    """Run the control model `combination` of the run in `folder` from its initial posture (at rest, the
    reference posture) to every target (n, 2) m; {"targets": per-target rows, "summary": ...}."""
    import jax.numpy as jnp

    import jaxarm
    from experiments import control, reach_metrics

    config = config_as_run(folder)
    ev = config.evaluation
    steps = ev.steps if steps is None else steps
    if steps < ev.hold_steps:
        raise RunError(f"--steps must be >= evaluation.hold_steps ({ev.hold_steps}) of the run, got {steps}")
    pa, aa = config_schema.combination_parts(combination)
    p = arm_params(config)
    targets = np.asarray(targets, np.float64).reshape(-1, 2)
    reachable = reach_metrics.reachable(p, targets)
    if not reachable.any():
        raise RunError(f"none of the {len(targets)} targets is within the arm's reach (no posture inside the joint "
                       f"limits puts the hand within {1e3 * reach_metrics.REACHABLE_TOLERANCE_M:g} mm of it)")
    traj = control.run_reaches(p, policy(folder, config, p, pa), policy(folder, config, p, aa),
                               jaxarm.rest_state(p), jnp.asarray(targets, p.dtype), steps, ev.epsilon_m)
    metrics = reach_metrics.reach_metrics(traj, targets, ev.hold_steps, ev.tolerance_m, reachable)
    return {"run": str(folder), "controller": combination, "steps": steps, "hold_steps": ev.hold_steps,
            "tolerance_m": ev.tolerance_m, "reachable_tolerance_m": reach_metrics.REACHABLE_TOLERANCE_M,
            "targets": metrics["targets"], "summary": metrics["summary"]}


def summary(folder) -> str:
    """A short human summary of a run folder (finished or not)."""
    folder = pathlib.Path(folder)
    m = load_metrics(folder)
    lines = [f"run {m['config_name']} ({m['experiment']}, seed {m['seed']}) in {folder}: "
             f"{'complete' if m['complete'] else 'not complete'}, {m['wall_s']:.1f} s of stages"]
    if m.get("description"):
        lines.append(f"  {m['description']}")
    lines.append(f"config: {m['source']}, overrides: {', '.join(m['overrides']) or 'none'}")
    lines.append("stages done: " + ", ".join(f"{k} ({v['wall_s']:.1f} s)" for k, v in m["stages"].items()))
    for name, c in m.get("controllers", {}).items():
        lines.append(f"{name}: best fitness {c['best_fitness']:.4f} ({c['fitness']}), {counted(c['generations'], 'generation')} "
                     f"of {c['pop_size']}, {counted(c['hidden_nodes'], 'hidden node')}, "
                     f"{counted(c['enabled_connections'], 'enabled connection')}, {c['train_wall_s']:.1f} s (evaluation "
                     f"{c['eval_s']:.1f} s, reproduction {c['reproduction_s']:.1f} s)")
    if m.get("reach"):
        e = m["evaluation"]
        lines.append(f"reach: {e['n_targets']} held-out targets x {e['n_starts']} start posture(s), {e['steps']} steps")
        lines.append(reach_table(m))
    for report in sorted(folder.glob("*.md")):  # the tables of other kinds (table1.md, claims.md)
        lines += [f"{report.name}:", report.read_text().rstrip()]
    if m.get("figures"):
        lines.append("figures:")
        lines += [f"  {folder / path}" for path in m["figures"]]
    return "\n".join(lines)

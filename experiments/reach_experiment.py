"""The experiment kind "reach": its config schema and its runner, side by side.

Build the training sets, evolve the Position-Angle network and the Angle-Activation network(s) with NEAT (a
schedule of fitness stages each, `experiments.training`), evaluate closed-loop reaching on held-out targets
for every listed controller combination, draw the figures. The schema's defaults are the quick settings
(`experiments/configs/quick.toml`): an empty config runs the working design end to end in 1-2 minutes. The
tables of the training sets and of the network scalings live beside the code they configure
(`experiments.datasets`, `experiments.features`); `experiments.seeds` runs the whole experiment once per
seed.

Run folder (besides config.toml, config.json, metrics.json, log.txt, `experiments.runfolder`):

    datasets/NAME.npz, .json    training sets (`experiments.datasets.Dataset.save`: arrays + parameters)
    checkpoints/, controllers/  each controller's NEAT states, genomes and history (`experiments.training`)
    controllers/CONTROLLER.features.json  its input/output scaling (`experiments.features`)
    evaluation/COMBINATION.npz  hand-target error (T, n) and hand speed of every held-out reach
    figures/*.png
"""

from __future__ import annotations

import dataclasses
import math
import time

import jax.numpy as jnp
import numpy as np

import jaxarm
from experiments import control, datasets, features, figures, reach_metrics, reference, tasks
from experiments.datasets import (
    AngleActivationPaperSetConfig, AngleActivationWorkingSetConfig, ClosedLoopReachSetConfig, PositionAngleSetConfig,
)
from experiments.features import (
    PA_TARGET_FRAMES, PAPER_AA_INPUTS, AngleActivationFeaturesConfig, PositionAngleFeaturesConfig,
)
from experiments.runfolder import RunError, RunFolder, read_config, read_json
from experiments.schema import ConfigError, ExperimentConfig, build, join, neat_config, neat_table, option
from experiments.training import (
    RefineConfig, arm_params, controller_files, controller_metrics, refine_controller, single_network, stage_key, train,
)
from jaxneat.genome_io import load_genome, save_npz


# ---------------------------------------------------------------------------------------------------------
# Config
# ---------------------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class ReachDatasetsConfig:
    position_angle: PositionAngleSetConfig = option(PositionAngleSetConfig(), "Position-Angle training set")
    angle_activation_working: AngleActivationWorkingSetConfig = option(
        AngleActivationWorkingSetConfig(), "Angle-Activation training set of the working design")
    angle_activation_paper: AngleActivationPaperSetConfig = option(
        AngleActivationPaperSetConfig(), "Angle-Activation training set of the paper (built when that "
        "controller is enabled)")
    closed_loop_reaches: ClosedLoopReachSetConfig = option(
        ClosedLoopReachSetConfig(), "reaches of the closed-loop fitness stages (built when a stage uses them)")
    closed_loop_refinement: ClosedLoopReachSetConfig = option(
        ClosedLoopReachSetConfig(n_long=32, n_short=64, seed=2718), "reaches of the gradient refinement (built "
        "when a controller's refine.steps > 0): more than the stages' and others, so that the refinement "
        "does not fit the reaches NEAT selected on")


FITNESSES = ("regression", "closed_loop")


@dataclasses.dataclass(frozen=True)
class StageConfig:
    """One NEAT training stage: the population evolves `generations` more generations under this fitness."""

    fitness: str = option("regression", "regression: fit the controller's training set (1 / (1 + NRMSE)); "
                          "closed_loop: hold the hand on the target in closed-loop reaches", choices=FITNESSES)
    generations: int = option(20, "generations of this stage", low=1)
    fitness_threshold: float | None = option(None, "end the stage early once the best fitness reaches this "
                                             "(unset: never)", low=0.0, high=1.0)
    chunk_size: int = option(1024, "regression: samples per evaluation chunk (memory, not results)", low=1)
    near_target_boost: float = option(0.0, "regression of a Position-Angle net: samples whose target is within "
                                      "1 cm of the hand weigh 1 + this (the final approach decides the last "
                                      "millimetres)", low=0.0)
    steps: int = option(tasks.CLOSED_LOOP_STEPS, "closed_loop: control steps per reach", low=1)
    hold_steps: int = option(reach_metrics.HOLD_STEPS, "closed_loop: the cost is the mean error over the last this "
                             "many steps", low=1)
    tolerance_m: float = option(reach_metrics.TOLERANCE_M, "closed_loop: error unit of the cost (and the held "
                                "criterion), m", low=0.0, low_open=True)
    cap_m: float = option(tasks.CAP_M, "closed_loop: errors are capped at this in the cost, m", low=0.0, low_open=True)
    epsilon_m: float = option(control.DEFAULT_EPSILON_M, "closed_loop: MSAP stop radius, m", low=0.0)
    position_angle: str = option("neat", "closed_loop: the Position-Angle stage in the loop: the evolved "
                                 "network or the damped least-squares map", choices=("neat", "dls"))

    def check(self, path):
        if self.fitness != "regression" and self.near_target_boost:
            raise ConfigError(f"{join(path, 'near_target_boost')}: only for regression stages, got "
                              f"{self.near_target_boost} with fitness {self.fitness!r}")
        if self.fitness == "closed_loop" and self.hold_steps > self.steps:
            raise ConfigError(f"{join(path, 'hold_steps')}: must be <= steps ({self.steps}), got {self.hold_steps}")


class _Controller:
    """What both controller tables check: the NEAT table and a non-empty schedule (`check_stage` per stage)."""

    def check(self, path):
        refine_every = self.neat_config(path).refine_every
        if refine_every:
            raise ConfigError(f"{join(path, 'neat')}.refine_every: gradient refinement inside the NEAT loop is not "
                              f"part of reach runs (the claims experiment measures it; an Angle-Activation "
                              f"controller's refine table refines its evolved net), got {refine_every}")
        if not self.stages:
            raise ConfigError(f"{join(path, 'stages')}: needs at least one stage")
        for i, stage in enumerate(self.stages):
            self.check_stage(f"{join(path, 'stages')}.{i}", stage)
            if self.recurrent and stage.fitness != "closed_loop":
                raise ConfigError(f"{join(path, 'stages')}.{i}.fitness: a recurrent network (recurrent = true) "
                                  f"trains on closed-loop reaches only (its memory needs time steps), got "
                                  f"{stage.fitness!r}")

    def neat_config(self, path):
        where = join(path, "neat")
        if "feed_forward" in self.neat:
            raise ConfigError(f"{where}.feed_forward: set by the Angle-Activation controllers' recurrent option, "
                              "not in the neat table")
        return neat_config({**self.neat, "feed_forward": not self.recurrent}, self.features.num_inputs,
                           self.num_outputs, where)


@dataclasses.dataclass(frozen=True)
class PositionAngleControllerConfig(_Controller):
    enabled: bool = option(True, "the controller can be used: trained if an evaluated combination needs it")
    features: PositionAngleFeaturesConfig = option(
        PositionAngleFeaturesConfig(target_frames=PA_TARGET_FRAMES), "input/output scaling")
    neat: dict = option(neat_table(150, tasks.PA_NEAT_OVERRIDES), "jaxneat.NEATConfig options (any key of the "
                        "jaxneat section): the keys given override these, which override the preset (paper or "
                        "neat-python); inputs and outputs come from the features")
    stages: tuple[StageConfig, ...] = option([StageConfig("regression", 100, near_target_boost=4.0)],
                                             "the training schedule")

    num_outputs = 3
    recurrent = False  # feed-forward only: it trains on its dataset
    refine = RefineConfig()  # no refinement on a closed loop: it trains on its dataset

    @staticmethod
    def check_stage(where, stage):
        if stage.fitness != "regression":
            raise ConfigError(f"{where}.fitness: the Position-Angle network trains on its dataset only "
                              f"('regression'), got {stage.fitness!r}")


@dataclasses.dataclass(frozen=True)
class AngleActivationControllerConfig(_Controller):
    enabled: bool = option(True, "the controller can be used: trained if an evaluated combination needs it")
    features: AngleActivationFeaturesConfig = option(
        AngleActivationFeaturesConfig(), "input/output scaling")
    neat: dict = option(neat_table(100, tasks.AA_NEAT_OVERRIDES), "jaxneat.NEATConfig options (as for "
                        "position_angle)")
    stages: tuple[StageConfig, ...] = option([StageConfig("closed_loop", 40, position_angle="dls")],
                                             "the training schedule")
    recurrent: bool = option(False, "a recurrent network with memory (NEAT feed_forward = false: cycles and "
                             "self-loops; its node values carry over from one control step to the next, zero at "
                             "the start of every reach); closed-loop stages only")
    refine: RefineConfig = option(RefineConfig(), "gradient refinement of the evolved net after the last stage, "
                                  "on that stage's closed loop (experiments.training.refine_controller)")

    num_outputs = 9

    def check(self, path):
        super().check(path)
        if self.refine.steps and self.stages[-1].fitness != "closed_loop":
            raise ConfigError(f"{join(path, 'refine')}.steps: refinement runs the last stage's closed loop, but that "
                              f"stage's fitness is {self.stages[-1].fitness!r}")

    @staticmethod
    def check_stage(where, stage):
        if stage.near_target_boost:
            raise ConfigError(f"{where}.near_target_boost: only for Position-Angle nets (their samples have a "
                              f"target), got {stage.near_target_boost}")


# The paper-faithful pair: the paper's inputs, the NEAT paper's settings, regression on the paper's sets.
PAPER_PA = PositionAngleControllerConfig(
    enabled=False, features=PositionAngleFeaturesConfig(),
    neat={"preset": "paper", "output_activation": "tanh"}, stages=(StageConfig("regression", 150),))
PAPER_AA = AngleActivationControllerConfig(
    enabled=False, features=AngleActivationFeaturesConfig(inputs=PAPER_AA_INPUTS, excitation_scale="calibrated"),
    neat={"preset": "paper"}, stages=(StageConfig("regression", 150),))
# The working design's Angle-Activation net with memory, to compare with the feed-forward one in one run.
RECURRENT_AA = AngleActivationControllerConfig(enabled=False, recurrent=True)


@dataclasses.dataclass(frozen=True)
class ReachControllersConfig:
    position_angle: PositionAngleControllerConfig = option(
        PositionAngleControllerConfig(), "Position-Angle network (theta + target -> dtheta, Fig. 6), working "
        "design: the target seen from the three links")
    angle_activation_working: AngleActivationControllerConfig = option(
        AngleActivationControllerConfig(), "Angle-Activation network, working design: commanded fibre-length "
        "change and fibre velocities, evolved on closed-loop reaching")
    angle_activation_recurrent: AngleActivationControllerConfig = option(
        RECURRENT_AA, "Angle-Activation network, working design with memory: as angle_activation_working, but "
        "recurrent (its node values carry over between control steps)")
    position_angle_paper: PositionAngleControllerConfig = option(
        PAPER_PA, "Position-Angle network, the paper's design: theta and the target relative to the hand")
    angle_activation_paper: AngleActivationControllerConfig = option(
        PAPER_AA, "Angle-Activation network, the paper's design: l_CE, v_CE, dtheta (21 inputs) on the grid set "
        "(Fig. 7)")


# Combination parts: the controller each one needs (None: an analytic stage, always there).
PA_SOURCES = {"dls": None, "neat_pa": "position_angle", "neat_pa_paper": "position_angle_paper"}
AA_SOURCES = {"classical": None, "neat_aa_working": "angle_activation_working",
              "neat_aa_recurrent": "angle_activation_recurrent", "neat_aa_paper": "angle_activation_paper"}
SOURCE_CONTROLLERS = {**PA_SOURCES, **AA_SOURCES}
# Training order (the closed-loop stages may use the evolved Position-Angle network) and NEAT seed offsets.
CONTROLLERS = {"position_angle": 0, "angle_activation_working": 1, "angle_activation_recurrent": 4,
               "position_angle_paper": 3, "angle_activation_paper": 2}


def combination_parts(name: str) -> tuple[str, str]:
    """(Position-Angle source, Angle-Activation source) of a combination name: "reference" (= dls+classical)
    or "PA+AA" with PA in PA_SOURCES and AA in AA_SOURCES."""
    if name == "reference":
        return "dls", "classical"
    pa, _, aa = name.partition("+")
    if pa not in PA_SOURCES or aa not in AA_SOURCES:
        raise ConfigError(f"{name!r}: expected 'reference' or PA+AA with PA one of {', '.join(PA_SOURCES)} and AA "
                          f"one of {', '.join(AA_SOURCES)}")
    return pa, aa


@dataclasses.dataclass(frozen=True)
class EvaluationConfig:
    n_targets: int = option(30, "held-out targets (disjoint from every training target)", low=1)
    seed: int = option(reach_metrics.HELD_OUT_SEED, "seed of the held-out targets", low=0)
    min_distance_m: float = option(reach_metrics.MIN_DISTANCE_M, "least distance of a held-out target from every "
                                   "training target, m", low=0.0)
    range_fraction: float = option(0.7, "held-out targets from the middle fraction of each joint's range",
                                   low=0.0, high=1.0, low_open=True)
    n_starts: int = option(1, "start postures, at rest: the reference posture (the run's initial posture) "
                           "first, then random ones", low=1)
    starts_seed: int = option(reach_metrics.STARTS_SEED, "seed of the random start postures", low=0)
    steps: int = option(control.DEFAULT_STEPS, "control steps (50 ms) per reach", low=1)
    epsilon_m: float = option(control.DEFAULT_EPSILON_M, "MSAP stop radius, m", low=0.0)
    hold_steps: int = option(reach_metrics.HOLD_STEPS, "success = held: error below tolerance_m after each of the "
                             "last this many steps", low=1)
    tolerance_m: float = option(reach_metrics.TOLERANCE_M, "success tolerance, m", low=0.0, low_open=True)
    combinations: tuple[str, ...] = option(
        ["reference", "neat_pa+classical", "neat_pa+neat_aa_working", "dls+neat_aa_working"],
        "controller combinations: reference (DLS + classical) or PA+AA, PA in {dls, neat_pa, neat_pa_paper}, AA "
        "in {classical, neat_aa_working, neat_aa_recurrent, neat_aa_paper}")

    def check(self, path):
        if self.hold_steps > self.steps:
            raise ConfigError(f"{join(path, 'hold_steps')}: must be <= steps ({self.steps}), got {self.hold_steps}")
        if not self.combinations or len(set(self.combinations)) != len(self.combinations):
            raise ConfigError(f"{join(path, 'combinations')}: must be distinct names, got {list(self.combinations)}")
        for i, name in enumerate(self.combinations):
            try:
                combination_parts(name)
            except ConfigError as error:
                raise ConfigError(f"{join(path, 'combinations')}.{i}: {error}") from None


@dataclasses.dataclass(frozen=True)
class FiguresConfig:
    enabled: bool = option(True, "draw the figures (PNG)")
    target_offset_m: tuple[float, ...] = option([-0.05, -0.15], "Figs. 8-10: the target relative to the hand at "
                                                "the initial posture (the paper's (-0.05, -0.15)), m", length=2)
    partial_steps: int = option(4, "Fig. 9: the posture after this many control steps", low=1)


@dataclasses.dataclass(frozen=True)
class ReachConfig(ExperimentConfig):
    seeds: tuple[int, ...] = option([], "run the whole experiment once per seed (NEAT seed N in seeds/seedN/) and "
                                    "report every combination's mean and 95 % interval over them; empty: one run "
                                    "with `seed`", low=0)
    datasets: ReachDatasetsConfig = option(ReachDatasetsConfig(), "training sets (experiments.datasets)")
    controllers: ReachControllersConfig = option(ReachControllersConfig(), "the two neurocontrollers")
    evaluation: EvaluationConfig = option(EvaluationConfig(), "closed-loop reaching on held-out targets")
    figures: FiguresConfig = option(FiguresConfig(), "figures")

    def check(self, path):
        if len(set(self.seeds)) != len(self.seeds):
            raise ConfigError(f"seeds: must be distinct, got {list(self.seeds)}")
        if self.seeds and self.seed != 0:
            raise ConfigError(f"seed: set by seeds ({list(self.seeds)}); leave seed out (or 0), got {self.seed}")
        for i, name in enumerate(self.evaluation.combinations):
            for part in combination_parts(name):
                controller = SOURCE_CONTROLLERS[part]
                if controller and not getattr(self.controllers, controller).enabled:
                    raise ConfigError(f"evaluation.combinations.{i}: {name!r} needs controllers.{controller}.enabled "
                                      "= true")
        for name, controller in self.enabled_controllers().items():
            for i, stage in enumerate(controller.stages):
                if stage.fitness == "closed_loop" and stage.position_angle == "neat" and \
                        not self.controllers.position_angle.enabled:
                    raise ConfigError(f"controllers.{name}.stages.{i}.position_angle: 'neat' needs "
                                      "controllers.position_angle.enabled = true")

    def enabled_controllers(self) -> dict:
        """{name: controller config} of the enabled controllers, in training order."""
        return {name: c for name in CONTROLLERS if (c := getattr(self.controllers, name)).enabled}

    def trained_controllers(self) -> dict:
        """{name: controller config} of the enabled controllers that the run trains, in training order: those an
        evaluated combination uses, and the Position-Angle net if a closed-loop stage of one of them has it in
        the loop. The others would be trained for nothing (`skipped_controllers`)."""
        used = {SOURCE_CONTROLLERS[part] for name in self.evaluation.combinations for part in combination_parts(name)}
        for name in list(used):
            stages = getattr(self.controllers, name).stages if name else ()
            if any(s.fitness == "closed_loop" and s.position_angle == "neat" for s in stages):
                used.add("position_angle")
        return {name: c for name, c in self.enabled_controllers().items() if name in used}

    def skipped_controllers(self) -> list[str]:
        """The enabled controllers that no evaluated combination uses (not trained)."""
        return [name for name in self.enabled_controllers() if name not in self.trained_controllers()]


# ---------------------------------------------------------------------------------------------------------
# Runner: datasets -> Position-Angle net -> Angle-Activation net(s) -> closed-loop reaching -> figures
# ---------------------------------------------------------------------------------------------------------

_BUILDERS = {"position_angle": "position_angle_paper", "angle_activation_working": "angle_activation_working",
             "angle_activation_paper": "angle_activation_paper", "closed_loop_reaches": "closed_loop_reaches",
             "closed_loop_refinement": "closed_loop_reaches"}
# the training set of each controller's regression stages
_REGRESSION_SET = {"position_angle": "position_angle", "position_angle_paper": "position_angle",
                   "angle_activation_working": "angle_activation_working",
                   "angle_activation_paper": "angle_activation_paper"}


def controllers(config) -> list[tuple[str, object, int]]:
    """(name, controller config, NEAT seed) of every controller the run trains, in training order."""
    return [(name, c, config.seed + CONTROLLERS[name]) for name, c in config.trained_controllers().items()]


def needed_datasets(config) -> list[str]:
    """The training sets the stages use: each controller's regression set, the closed-loop reaches."""
    names = []
    for name, controller, _ in controllers(config):
        for stage in controller.stages:
            needed = _REGRESSION_SET[name] if stage.fitness == "regression" else "closed_loop_reaches"
            if needed not in names:
                names.append(needed)
        if controller.refine.steps and "closed_loop_refinement" not in names:
            names.append("closed_loop_refinement")
    return names


def build_dataset(name: str, config, p):
    params = dataclasses.asdict(getattr(config.datasets, name))
    if name == "angle_activation_paper":  # the blocks the paper controller's inputs are computed from
        inputs = config.controllers.angle_activation_paper.features.inputs
        needed = {source for block in inputs for source in features.DERIVED_BLOCKS.get(block, (block,))}
        params["input_blocks"] = tuple(b for b in features.AA_INPUT_BLOCKS if b in needed)
    return getattr(datasets, _BUILDERS[name])(p, **params)


def make_features(name: str, config, p):
    """The input/output scaling of controller `name` (`experiments.features`) for the arm `p`."""
    f = getattr(config.controllers, name).features
    if isinstance(f, features.PositionAngleFeaturesConfig):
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


def policy(folder, config, p, source: str, chosen=None, own_size=False):
    """The policy stage `source` (a key of PA_SOURCES or AA_SOURCES) of a run; `chosen`: the path of another genome
    of the same controller (e.g. the best of a training stage) to use in place of the controller's; `own_size`: as
    for `training.single_network`."""
    if source == "dls":
        d = config.datasets.position_angle
        return reference.dls_policy(p, math.radians(d.max_step_deg), d.damping_m)
    if source == "classical":
        return reference.classical_policy(p)
    name = SOURCE_CONTROLLERS[source]
    genome_path, features_path = controller_files(folder, name)
    if not genome_path.exists() or not features_path.exists():
        raise RunError(f"{source}: the run in {folder} has no trained {name} controller ({genome_path})")
    controller = getattr(config.controllers, name)
    genome = load_genome(genome_path if chosen is None else chosen)
    net = single_network(genome, controller.neat_config(f"controllers.{name}"), own_size)
    return control.network_policy(net, features.load(features_path), p)


def _dataset(rf: RunFolder, name: str):
    return datasets.Dataset.load(rf.path / "datasets" / name)


def make_task(rf: RunFolder, config, p, name: str, features, stage, reaches="closed_loop_reaches"):
    """The NEAT fitness of one training stage of controller `name` (`experiments.tasks`); a closed-loop stage
    runs the reaches of dataset `reaches`."""
    if stage.fitness == "regression":
        dataset = _dataset(rf, _REGRESSION_SET[name])
        weights = tasks.near_target_weights(dataset, boost=stage.near_target_boost) if stage.near_target_boost else None
        return tasks.RegressionTask(dataset, features, weights=weights, chunk_size=stage.chunk_size, p=p)
    position_angle = policy(rf.path, config, p, "dls" if stage.position_angle == "dls" else "neat_pa", own_size=True)
    return tasks.ClosedLoopTask.from_dataset(p, position_angle, features, _dataset(rf, reaches),
                                             steps=stage.steps, epsilon_m=stage.epsilon_m,
                                             hold_steps=stage.hold_steps, tolerance_m=stage.tolerance_m,
                                             cap_m=stage.cap_m)


def evaluation_targets(rf: RunFolder, config, p):
    """(held-out targets (n, 2), start postures (k, 3)): targets at least min_distance_m from every training
    target (the Position-Angle set's and the closed-loop reaches')."""
    ev = config.evaluation
    exclude = [np.zeros((0, 2))]  # a run that trains no controller builds no set: nothing to exclude
    if (rf.path / "datasets" / "position_angle.npz").exists():
        exclude.append(np.asarray(_dataset(rf, "position_angle").meta["params"]["targets_m"], np.float64).reshape(-1, 2))
    for reaches in ("closed_loop_reaches", "closed_loop_refinement"):
        if (rf.path / "datasets" / f"{reaches}.npz").exists():
            exclude.append(np.asarray(_dataset(rf, reaches).targets, np.float64))
    targets = reach_metrics.held_out_targets(p, ev.n_targets, ev.seed, np.concatenate(exclude), ev.min_distance_m,
                                             ev.range_fraction)
    starts = reach_metrics.start_postures(p, ev.n_starts, ev.starts_seed, ev.range_fraction)
    return np.asarray(targets), np.asarray(starts)


def figure_target(p, config):
    """The target of Figs. 8-10: the hand at the reference posture plus figures.target_offset_m."""
    return np.asarray(jaxarm.endpoint(p, p.reference_posture_rad), np.float64) + np.asarray(config.figures.target_offset_m)


def evaluation_pairs(folder, config, p, parts, replaced=None):
    """The policy pairs of `parts` ((PA, AA) sources) as the evaluation runs them: one compiled program for all
    (`control.as_one_program`). `replaced`: {source: policy} to run in place of those sources' stages."""
    stages = {source: policy(folder, config, p, source) for pair in parts for source in pair} | (replaced or {})
    return control.as_one_program([(stages[pa], stages[aa]) for pa, aa in parts])


def evaluate(rf: RunFolder, config, p) -> dict:
    """Closed-loop reaching of every combination from every start posture to every held-out target, every
    combination the same compiled program (`control.as_one_program`). The reach of Figs. 8-10 (from rest at
    the reference posture) runs in the same batch, as its last reach, so that it needs no compilation of its
    own; it is saved with the errors but counts in no metric."""
    ev = config.evaluation
    targets, starts = evaluation_targets(rf, config, p)
    n = len(targets)
    start, all_targets = reach_metrics.evaluation_reaches(p, targets, starts, figure_target(p, config))
    held_out = slice(0, len(all_targets) - 1)
    parts = [combination_parts(c) for c in ev.combinations]
    pairs = evaluation_pairs(rf.path, config, p, parts)
    results = {}
    for combination, (pa, aa) in zip(ev.combinations, pairs):  # one compile in all: the first call's
        begin = time.perf_counter()
        traj = control.run_reaches(p, pa, aa, start, jnp.asarray(all_targets, p.dtype), ev.steps, ev.epsilon_m)
        traj = type(traj)(*(np.asarray(field) for field in traj))
        figure_reach = type(traj)(*(field[:, -1] for field in traj))
        traj = type(traj)(*(field[:, held_out] for field in traj))
        save_npz(rf.file("evaluation", f"{combination}.npz"), error_m=traj.error_m, speed_mps=traj.speed_mps,
                  figure_theta=np.concatenate([np.asarray(start.theta[-1:]), figure_reach.theta]),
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
               f"mm, p95 {1e3 * s['p95_error_m']:.2f} mm", f"[evaluate] {combination}: {reach_metrics.summary_line(results[combination])}")
    rf.metrics["evaluation"] = {
        "n_targets": n, "n_starts": len(starts), "n_reaches": n * len(starts), "steps": ev.steps,
        "hold_steps": ev.hold_steps, "tolerance_m": ev.tolerance_m, "epsilon_m": ev.epsilon_m,
        "targets_m": targets.tolist(), "start_postures_rad": starts.tolist(),
    }
    rf.metrics["reach"] = results
    return {}


def draw_figures(rf: RunFolder, config, p) -> dict:
    out = rf.path / "figures"
    paths = []
    variants = [c for c in config.evaluation.combinations
                if all(SOURCE_CONTROLLERS[part] for part in combination_parts(c))]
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
    refined = {name: r["training_fitness_after"] for name in trained
               if (r := rf.metrics["controllers"][name].get("refine")) and r["accepted"]}
    paths.append(figures.fitness_curves(histories, out / "fitness_curves.png", refined))
    for name in trained:
        genome_path, features_path = controller_files(rf.path, name)
        paths.append(figures.network(load_genome(genome_path), features.load(features_path),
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
            features.save(rf.file("controllers", features_path.name), make_features(name, config, p))
        scaling = features.load(features_path)
        neat = controller.neat_config(f"controllers.{name}")
        train(rf, name, neat, controller.stages,
              lambda stage, name=name, scaling=scaling: make_task(rf, config, p, name, scaling, stage),
              seed, config.run.checkpoint_every, budget)
        if controller.refine.steps:
            last = controller.stages[-1]
            refine_controller(rf, name, neat, controller.refine, stage_key(len(controller.stages) - 1, last),
                              {kind: make_task(rf, config, p, name, scaling, last, reaches)
                               for kind, reaches in (("refinement", "closed_loop_refinement"),
                                                     ("training", "closed_loop_reaches"))})
        rf.metrics["controllers"][name] = controller_metrics(rf, name, controller)
        rf.save()
    rf.stage("evaluate", lambda: evaluate(rf, config, p))
    if config.figures.enabled:
        rf.stage("figures", lambda: draw_figures(rf, config, p))
    rf.say("reach on held-out targets:\n" + reach_metrics.reach_table(rf.metrics))
    for path in rf.metrics.get("figures", []):
        rf.say(str(rf.path / path))


def config_of(folder) -> ReachConfig:
    """The config a reach run folder was run with (a RunError for a folder that is not a reach run)."""
    data = read_config(folder)
    if data.get("experiment") != "reach":
        raise RunError(f"{folder}: a run of kind {data.get('experiment')!r}, not a reach run (the only kind with "
                       "controllers to reach with)")
    return build(ReachConfig, data)


def reach_targets(folder, targets, steps: int | None = None, combination: str = "neat_pa+neat_aa_working") -> dict:
    """Run the control model `combination` of the run in `folder` from its initial posture (at rest, the
    reference posture) to every target (n, 2) m; {"targets": per-target rows, "summary": ...}."""
    config = config_of(folder)
    ev = config.evaluation
    steps = ev.steps if steps is None else steps
    if steps < ev.hold_steps:
        raise RunError(f"--steps must be >= evaluation.hold_steps ({ev.hold_steps}) of the run, got {steps}")
    pa, aa = combination_parts(combination)
    p = arm_params(config)
    targets = np.asarray(targets, np.float64).reshape(-1, 2)
    reachable = reach_metrics.reachable(p, targets)
    if not reachable.any():
        x, y = reach_metrics.nearest_reachable_point(p, targets[0])
        raise RunError(f"none of the {len(targets)} targets is within the arm's reach (no posture inside the joint "
                       f"limits puts the hand within {1e3 * reach_metrics.REACHABLE_TOLERANCE_M:g} mm of it); the "
                       f"reachable point nearest to the first, ({targets[0][0]:g}, {targets[0][1]:g}) m, is "
                       f"({x:.3f}, {y:.3f}) m")
    traj = control.run_reaches(p, policy(folder, config, p, pa), policy(folder, config, p, aa),
                               jaxarm.rest_state(p), jnp.asarray(targets, p.dtype), steps, ev.epsilon_m)
    metrics = reach_metrics.reach_metrics(traj, targets, ev.hold_steps, ev.tolerance_m, reachable)
    return {"run": str(folder), "controller": combination, "steps": steps, "hold_steps": ev.hold_steps,
            "tolerance_m": ev.tolerance_m, "reachable_tolerance_m": reach_metrics.REACHABLE_TOLERANCE_M,
            "targets": metrics["targets"], "summary": metrics["summary"]}

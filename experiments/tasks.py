"""NEAT fitness functions of the two neurocontrollers: each maps a whole population's compiled networks
(`jaxneat.network.Networks`, P genomes) to a fitness (P,) in [0, 1], higher is better, in one vectorised
call, and reports its components per genome.

- `RegressionTask` (training-set fitness, paper III.C-D): with network-unit inputs x_s and targets y_s
  (`experiments.features`, O outputs) and sample weights w_s,
      wmse = sum_s w_s ||net(x_s) - y_s||^2 / (O sum_s w_s),
      fitness = 1 / (1 + sqrt(wmse / reference_mse)),
  reference_mse being the weighted variance of the targets about their weighted mean, so predicting the
  mean scores 0.5 and a perfect fit 1. One `jaxneat.network.population_loss` call (chunked over samples).
  Components: wmse, nrmse = sqrt(wmse / reference_mse).
- `ClosedLoopTask` (closed-loop fitness of an Angle-Activation population): every genome drives the arm
  on the same R reaches (MSAP, `experiments.control.run_reaches_population`, a fixed Position-Angle
  stage); with e_rt the hand-target distance after step t of reach r and the last H = hold_steps steps,
      cost_r = mean_{t > T-H} min(e_rt, cap_m) / tolerance_m,   fitness = 1 / (1 + mean_r cost_r),
  so a controller that holds every hand 1 mm from its target scores 1 / 1.1 = 0.91, one that holds it
  at 1 cm 0.5. A diverged (non-finite) reach costs cap_m / tolerance_m and is counted.
  Components: mean_final_error_m, held_fraction (below tolerance over the last H steps), nonfinite.
  `ClosedLoopTask.refinement()` is the same cost as a `jaxneat.refine` loss (mean_r cost_r per genome),
  differentiated through the loop and the arm's dynamics: the reach experiment's gradient refinement.

Recommended settings (what makes NEAT reach the goals; `python -m experiments run quick` and `paper` run them,
docs/results.md has the measured numbers):

- Position-Angle: `datasets.position_angle_paper` (31 targets x 200 steps, noise 1 deg, clean DLS labels),
  `pa_features` (theta and the target offset seen from the three links: the Jacobian-transpose step is linear
  in these, so NEAT's minimal genome already steers; saturating at 5 cm), `pa_neat_config` (the "paper"
  preset with `PA_NEAT_OVERRIDES`: tanh hidden nodes, clamped outputs, per-gene weight mutation 0.2 of power
  0.2 instead of 0.9 of 0.5, more structural mutation, 8 species), `RegressionTask` with
  `near_target_weights` (samples within 1 cm of the target count 5 times). Population 150; 100 generations
  (quick, ~30 s) or 300 (paper).
- Angle-Activation, working design: `ClosedLoopTask.from_dataset` on `datasets.closed_loop_reaches`
  (long reaches from the reference posture plus short ones from moving states, 30 steps, hold over the
  last 10), DLS Position-Angle stage in the loop; `aa_features` (commanded fibre-length change and fibre
  velocities: the command and the state in muscle coordinates, where a muscle-space PD law is linear;
  excitations = relu outputs x `features.inertial_excitation_scale`); `aa_neat_config` (`AA_NEAT_OVERRIDES`:
  small initial weights, per-gene mutation 0.2 of 0.2, slow structural growth, preset capacities).
  Quick: population 100, 40 generations, 6 + 10 reaches; paper: 150, 150 generations, 8 + 16 reaches.
  Adding the current activation as an input (27 inputs) learned more slowly in the same budget.
- Paper-faithful: the "paper" preset unchanged (tanh outputs for the Position-Angle net's +-5 deg),
  the paper's inputs, `RegressionTask` on `datasets.position_angle_paper` / `angle_activation_paper`.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

import jaxarm
from experiments import features as _features
from experiments.features import AA_INPUTS, PA_TARGET_FRAMES, dataset_blocks
from experiments.control import DEFAULT_EPSILON_M, network_policy, run_reaches_population
from experiments.reach_metrics import HOLD_STEPS, TOLERANCE_M
from jaxneat.config import NEATConfig
from jaxneat.network import population_loss
from jaxneat.refine import Refinement


# ---------------------------------------------------------------------------------------------------------
# Recommended settings (the quick and paper configs run them; docs/results.md has the numbers)
# ---------------------------------------------------------------------------------------------------------

# Position-Angle: the paper's set, the target offset seen from the three links (`features.PA_TARGET_FRAMES`),
# tanh hidden nodes, clamped outputs x 5 deg.
PA_NEAT_OVERRIDES = dict(
    activation_default="tanh", activation_options=("tanh",), output_activation="clamped",
    weight_init_stdev=0.5, weight_mutate_rate=0.2, weight_mutate_power=0.2, weight_replace_rate=0.02,
    node_add_prob=0.1, conn_add_prob=0.2, target_num_species=8,
)
# Angle-Activation (working design): the command and the state in muscle coordinates (`features.AA_INPUTS`),
# relu outputs x the inertial excitation scale, small initial weights (the excitations a feedback law needs are
# small), closed-loop fitness.
AA_NEAT_OVERRIDES = dict(
    activation_default="tanh", activation_options=("tanh",), output_activation="relu",
    weight_init_stdev=0.1, weight_mutate_rate=0.2, weight_mutate_power=0.2, weight_replace_rate=0.02,
    node_add_prob=0.05, conn_add_prob=0.1, target_num_species=8,
    initial_node_capacity=64, initial_conn_capacity=512,
)

# The closed-loop fitness: control steps per reach, and the error cap of its cost (m).
CLOSED_LOOP_STEPS, CAP_M = 30, 0.1


def near_target_weights(dataset, radius_m=0.01, boost=4.0):
    """Sample weights (S,) of a Position-Angle dataset: 1 + boost for samples whose target is within radius_m
    of the hand (the final approach decides the last millimetres), 1 elsewhere."""
    rel = dataset_blocks(dataset, ("target_rel",))["target_rel"]
    return (1.0 + boost * (np.linalg.norm(rel, axis=1) < radius_m)).astype(np.float32)


def pa_features(p, target_frames=PA_TARGET_FRAMES, **kwargs):
    """The recommended Position-Angle scaling (`features.PositionAngleFeatures.for_arm`)."""
    return _features.PositionAngleFeatures.for_arm(p, target_frames=target_frames, **kwargs)


def aa_features(p, inputs=AA_INPUTS, **kwargs):
    """The recommended Angle-Activation scaling: `inputs`, excitations x `features.inertial_excitation_scale`."""
    kwargs.setdefault("excitation_scale", _features.inertial_excitation_scale(p))
    return _features.AngleActivationFeatures.for_arm(p, inputs=inputs, **kwargs)


def pa_neat_config(features, **overrides) -> NEATConfig:
    """NEATConfig: the "paper" preset with `PA_NEAT_OVERRIDES`, then `overrides` (e.g. pop_size)."""
    return NEATConfig.preset("paper", num_inputs=features.num_inputs, num_outputs=features.num_outputs,
                             **{**PA_NEAT_OVERRIDES, **overrides})


def aa_neat_config(features, **overrides) -> NEATConfig:
    """NEATConfig: the "paper" preset with `AA_NEAT_OVERRIDES`, then `overrides` (e.g. pop_size)."""
    return NEATConfig.preset("paper", num_inputs=features.num_inputs, num_outputs=features.num_outputs,
                             **{**AA_NEAT_OVERRIDES, **overrides})


class FitnessResult(NamedTuple):
    """fitness (P,) float64 in [0, 1]; components: {name: (P,) float64 array}."""

    fitness: np.ndarray
    components: dict


def _weighted_square_error(prediction, target_and_weight):
    target, weight = target_and_weight
    return weight * jnp.sum(jnp.square(prediction - target))


def regression_fitness(nets, inputs, targets, weights=None, reference_mse=None, chunk_size=1024) -> FitnessResult:
    """The training-set fitness of every genome of `nets` (module docstring). inputs (S, I) and targets
    (S, O) in network units; weights (S,) >= 0 (default 1); reference_mse default: weighted target
    variance."""
    inputs = jnp.asarray(inputs, jnp.float32)
    targets = np.asarray(targets, np.float32)
    weights = np.ones(targets.shape[0], np.float32) if weights is None else np.asarray(weights, np.float32)
    if weights.shape != (targets.shape[0],) or not np.all(weights >= 0) or not weights.sum() > 0:
        raise ValueError(f"weights must be (S,) = ({targets.shape[0]},) non-negative with a positive sum")
    total_weight = float(weights.sum())
    if reference_mse is None:
        mean = (weights[:, None] * targets).sum(0) / total_weight
        reference_mse = float((weights[:, None] * np.square(targets - mean)).sum() / (total_weight * targets.shape[1]))
    if not reference_mse > 0:
        raise ValueError(f"reference_mse must be > 0 (are all targets equal?), got {reference_mse}")
    loss = population_loss(nets, inputs, (jnp.asarray(targets), jnp.asarray(weights)), _weighted_square_error,
                           chunk_size=chunk_size)
    wmse = np.asarray(loss, np.float64) / (total_weight * targets.shape[1])
    finite = np.isfinite(wmse)
    nrmse = np.where(finite, np.sqrt(np.where(finite, wmse, 0.0) / reference_mse), np.inf)
    fitness = np.where(finite, 1.0 / (1.0 + nrmse), 0.0)
    return FitnessResult(fitness, {"wmse": wmse, "nrmse": nrmse, "nonfinite": (~finite).astype(np.float64)})


class RegressionTask:
    """A callable fitness `task(nets) -> (P,)` for `jaxneat.neat.NEAT.run` on a dataset; the components of
    the last call are in `task.components`.

    dataset: an `experiments.datasets.Dataset`; features: its network scaling
    (`experiments.features.PositionAngleFeatures` / `AngleActivationFeatures`); weights: (S,) or None;
    p: the arm (needed by the fiber_length_change input).
    """

    def __init__(self, dataset, features, weights=None, chunk_size=1024, p=None):
        self.features = features
        inputs, targets = features.training_arrays(dataset, p)
        self.inputs = jnp.asarray(inputs)
        self.targets = targets
        self.weights = weights
        self.chunk_size = chunk_size
        self.components = {}

    def evaluate(self, nets) -> FitnessResult:
        return regression_fitness(nets, self.inputs, self.targets, self.weights, chunk_size=self.chunk_size)

    def __call__(self, nets):
        result = self.evaluate(nets)
        self.components = result.components
        return result.fitness


def closed_loop_cost(error_m, hold_steps, tolerance_m, cap_m):
    """Per-reach cost (module docstring) from errors (T, ..., R): returns (..., R) and the non-finite mask."""
    last = error_m[-hold_steps:]
    finite = jnp.all(jnp.isfinite(last), axis=0)
    cost = jnp.mean(jnp.minimum(jnp.where(jnp.isfinite(last), last, cap_m), cap_m), axis=0) / tolerance_m
    return jnp.where(finite, cost, cap_m / tolerance_m), ~finite


class ClosedLoopTask:
    """Closed-loop fitness of an Angle-Activation population (module docstring): `task(nets) -> (P,)`.

    p: the arm; position_angle: the fixed Position-Angle `Policy`; features: the Angle-Activation
    network's `AngleActivationFeatures`; start_state: an ArmState for all reaches or one per reach;
    targets (R, 2) m; steps, epsilon_m: the MSAP loop; hold_steps, tolerance_m, cap_m: the cost.
    devices: the devices the population is split over (`run_reaches_population`), by default all of
    `jax.local_devices()` (one unless the process asked for more, as the command line does on a CPU).
    The networks may be `jaxneat.recurrent.RecurrentNetworks` (a recurrent config): their node values are
    then carried through the control steps of every reach (`experiments.control.network_policy`).
    """

    @classmethod
    def from_dataset(cls, p, position_angle, features, dataset, **kwargs):
        """The task on the reaches of a `experiments.datasets.closed_loop_reaches` dataset."""
        if dataset.meta.get("kind") != "closed_loop_reaches":
            raise ValueError(f"expected a closed_loop_reaches dataset, got {dataset.meta.get('kind')!r}")
        theta, omega = dataset.inputs[:, :3], dataset.inputs[:, 3:6]
        start = jaxarm.ArmState(jnp.asarray(theta, p.dtype), jnp.asarray(omega, p.dtype),
                                jnp.zeros((dataset.size, 9), p.dtype))
        return cls(p, position_angle, features, start, dataset.targets, **kwargs)

    def __init__(self, p, position_angle, features, start_state, targets, steps=CLOSED_LOOP_STEPS,
                 epsilon_m=DEFAULT_EPSILON_M, hold_steps=HOLD_STEPS, tolerance_m=TOLERANCE_M, cap_m=CAP_M,
                 devices=None):
        if not 1 <= hold_steps <= steps:
            raise ValueError(f"hold_steps must be in [1, steps={steps}], got {hold_steps}")
        self.p, self.position_angle, self.features = p, position_angle, features
        self.start_state, self.targets = start_state, jnp.asarray(targets, p.dtype)
        self.steps, self.epsilon_m = steps, epsilon_m
        self.hold_steps, self.tolerance_m, self.cap_m = hold_steps, tolerance_m, cap_m
        self.devices = tuple(jax.local_devices() if devices is None else devices)
        self.components = {}

    def evaluate(self, nets) -> FitnessResult:
        traj = run_reaches_population(self.p, self.position_angle, network_policy(nets, self.features, self.p),
                                      self.start_state, self.targets, self.steps, self.epsilon_m,
                                      devices=self.devices)
        cost, nonfinite = closed_loop_cost(traj.error_m, self.hold_steps, self.tolerance_m, self.cap_m)
        held = jnp.all(traj.error_m[-self.hold_steps:] < self.tolerance_m, axis=0)
        cost, nonfinite, held, final = jax.device_get((cost, nonfinite, held, traj.error_m[-1]))
        fitness = 1.0 / (1.0 + np.asarray(cost, np.float64).mean(axis=1))
        final = np.where(np.isfinite(final), final, np.nan)
        return FitnessResult(fitness, {
            "mean_final_error_m": np.nanmean(np.where(nonfinite, np.nan, final), axis=1),
            "held_fraction": held.mean(axis=1).astype(np.float64),
            "nonfinite": nonfinite.sum(axis=1).astype(np.float64),
        })

    def __call__(self, nets):
        result = self.evaluate(nets)
        self.components = result.components
        return result.fitness

    def refinement(self) -> Refinement:
        """This fitness as a gradient-refinement loss (`jaxneat.refine`): every genome's mean_r cost_r,
        differentiated through the closed loop (the arm's dynamics included), on one device."""
        loss = ClosedLoopLoss(self.features, self.steps, self.epsilon_m, self.hold_steps, self.tolerance_m, self.cap_m)
        return Refinement(loss, (self.p, self.position_angle, self.start_state, self.targets))


@dataclasses.dataclass(frozen=True)
class ClosedLoopLoss:
    """`loss(nets, (p, position_angle, start_state, targets)) -> (P,)`: the mean closed-loop cost of every
    genome (`ClosedLoopTask`), a `jaxneat.refine.Refinement` loss. Hashable by value, so that one compiled
    refinement serves every controller with the same settings."""

    features: Any
    steps: int
    epsilon_m: float
    hold_steps: int
    tolerance_m: float
    cap_m: float

    def __call__(self, nets, data):
        p, position_angle, start_state, targets = data
        traj = run_reaches_population(p, position_angle, network_policy(nets, self.features, p), start_state,
                                      targets, self.steps, self.epsilon_m)
        cost, _ = closed_loop_cost(traj.error_m, self.hold_steps, self.tolerance_m, self.cap_m)
        return jnp.mean(cost, axis=-1)

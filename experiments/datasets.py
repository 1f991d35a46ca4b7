"""Training sets of the two neurocontrollers (paper section III.A-B, Table I) and the working design.

Every builder is a deterministic function of its keyword parameters (seed included) and returns a
`Dataset`: inputs (S, I) and targets (S, O) in physical units (rad, m, l_opt, v_max, excitations), and
`meta`, a JSON-serialisable dict of every parameter that made it plus the column layout
(meta["input_blocks"], meta["output_block"]; block names and sizes in `experiments.features.BLOCK_SIZES`).
The network scaling is applied later, by `experiments.features`.

- `position_angle_paper` (III.A, Fig. 5): 31 targets spread over the reach space (farthest-point sampling,
  `jaxarm.spread_targets`), a 200-step track from the initial posture towards each (6,200 samples). The
  paper "randomly gives joint rotations between [-5, +5] degrees"; here each applied rotation is the damped
  least-squares step (`experiments.reference.dls_step`, max |step| 5 deg) plus Gaussian noise
  (noise_deg), clipped to +-5 deg and to the range of motion; the label is the clean DLS step at the
  sample's posture (so the net learns a single-valued map, not the noise). Inputs theta (3), target_rel =
  target - hand (2); outputs dtheta (3) rad. Tracks are kinematic (the paper builds this set "by forward
  kinematics"); the arm's dynamics only enter the Angle-Activation sets.
- `angle_activation_paper` (III.B): each muscle's "max" is calibrated so that one control step from rest
  rotates its most-moved joint by 5 deg (`calibrate_max_excitation`); the excitations are all
  3^9 = 19,683 combinations of {0, 0.5, 1} x max (the paper misprints 72171). What the paper leaves open,
  and the choice here: each combination is applied for one control step (50 ms, excitation held) to a
  state spread over the workspace (states="workspace": theta uniform in the middle range_fraction of the
  range of motion, omega uniform in +-max_speed_rad_s with a near_rest_fraction of the samples scaled by
  near_rest_scale, activation uniform in [0, max]); states="rest" is the literal reading (every
  combination at the reference posture, at rest, a = 0). Recorded from the full dynamics: fibre lengths
  and velocities at the start of the step and the resulting rotation of all three joints. Inputs
  fiber_length, fiber_velocity, dtheta (21; more blocks on request); outputs the nine excitations.
- `angle_activation_working` (the design that works, docs/reach_design.md §3-5): stabilising, single-valued
  labels from the classical PD + static-optimisation stage (`experiments.reference.classical_activation`)
  evaluated at sampled states and commands. States: n_random drawn as above plus n_loop visited by the
  reference controller reaching random targets from random starts (where the closed loop goes).
  Commands: a dls_fraction of DLS steps towards random reachable targets, the rest uniform in the
  +-max_step box, of which a small_fraction is scaled by small_scale (small commands near the target are
  where the final millimetres come from). Inputs: every Angle-Activation block (theta, omega, activation,
  previous_excitation, fiber_length, fiber_velocity, dtheta: 45 columns), so any input design can be
  trained on the same set; outputs the teacher's nine excitations.
- `closed_loop_reaches`: the start states and targets of the reaches a closed-loop fitness
  (`experiments.tasks.ClosedLoopTask`) drives the arm through: the working design's Angle-Activation
  "training set" when it is evolved on closed-loop reaching rather than on labels. This is the
  recommended design for NEAT (`experiments.tasks`): evolution does not fit the BC labels of
  `angle_activation_working` closely enough for accurate reaching (an Adam-trained 16 x 16 MLP needs a
  normalised RMS error of about 0.1 for 97 % held; a single 16-unit tanh layer reaches 0.37 and 38 %), while a
  closed-loop fitness rewards exactly the stabilising behaviour. The BC set stays the teacher's labels
  for gradient-trained controllers (MLPs) and for label-based NEAT runs.
- `position_activation` (Table I): n_targets targets spread over the reach space; inputs the target (x, y)
  in m; outputs the nine activations that hold the hand there: the static optimisation of the reference
  controller at the posture that reaches the target, at rest (desired torque zero, so the activations
  cancel the passive muscle torques), with a co-contraction floor activation_floor (default 0.05: without
  gravity a floor of 0 gives all-zero activations at most postures, nothing to learn).
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import json
import math
import pathlib
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

import jaxarm
from experiments import reference
from experiments.control import observe, run_reaches
from experiments.features import AA_INPUT_BLOCKS, BLOCK_SIZES, PAPER_AA_INPUTS, block_columns
from experiments.schema import option
from jaxneat.genome_io import save_npz, write_atomically

FORMAT_VERSION = 1

# Module-level jitted batch helpers: built once, so every builder call with the same shapes reuses them.
spread_targets = jax.jit(jaxarm.spread_targets, static_argnums=(1, 2, 3, 4))
sample_workspace = jax.jit(jaxarm.sample_workspace, static_argnums=(2, 3))
_control_steps = jax.jit(jax.vmap(jaxarm.control_step, in_axes=(None, 0, 0)))
_dls_steps = jax.jit(jax.vmap(reference.dls_step, in_axes=(None, 0, 0, None, None)))
_endpoints = jax.jit(jax.vmap(jaxarm.endpoint, in_axes=(None, 0)))
_teacher = jax.jit(jax.vmap(reference.classical_activation, in_axes=(None, 0, 0, 0, None, None)),
                   static_argnums=(5,))


@jax.jit
def _observation_blocks(p, states, previous, dtheta):
    obs = jax.vmap(lambda s, e: observe(p, s, jnp.zeros(2, p.dtype), e))(states, previous)
    return {"theta": obs.theta, "omega": obs.omega, "activation": obs.activation,
            "previous_excitation": obs.previous_excitation, "fiber_length": obs.fiber_length,
            "fiber_velocity": obs.fiber_velocity, "dtheta": dtheta}


class Dataset(NamedTuple):
    """inputs (S, I) float32, targets (S, O) float32, meta: JSON-serialisable dict (module docstring)."""

    inputs: np.ndarray
    targets: np.ndarray
    meta: dict

    @property
    def size(self) -> int:
        return int(self.inputs.shape[0])

    def save(self, path) -> tuple[pathlib.Path, pathlib.Path]:
        """Write `<path>.npz` (inputs, targets) and `<path>.json` (meta), each atomically; returns both paths.

        A ".npz" or ".json" suffix of `path` is ignored. No pickle: `load` reads them with
        allow_pickle=False.
        """
        base = _base(path)
        _check(self)
        text = json.dumps(self.meta, indent=1, sort_keys=True, allow_nan=False)
        npz, meta = base.with_suffix(".npz"), base.with_suffix(".json")
        npz.parent.mkdir(parents=True, exist_ok=True)
        save_npz(npz, inputs=self.inputs, targets=self.targets)
        write_atomically(meta, text.encode())
        return npz, meta

    @staticmethod
    def load(path) -> "Dataset":
        """Read a dataset written by `save` (the same `path`), checking shapes against its meta."""
        base = _base(path)
        with open(base.with_suffix(".json")) as f:
            meta = json.load(f)
        with np.load(base.with_suffix(".npz"), allow_pickle=False) as data:
            dataset = Dataset(data["inputs"], data["targets"], meta)
        _check(dataset)
        return dataset


def _base(path):
    path = pathlib.Path(path)
    return path.with_suffix("") if path.suffix in (".npz", ".json") else path


def _check(dataset):
    meta = dataset.meta
    for key in ("kind", "input_blocks", "output_block", "num_samples"):
        if key not in meta:
            raise ValueError(f"dataset meta lacks {key!r}")
    inputs, targets = dataset.inputs, dataset.targets
    width = sum(BLOCK_SIZES[b] for b in block_columns(meta["input_blocks"]))
    if inputs.dtype != np.float32 or targets.dtype != np.float32:
        raise ValueError(f"inputs and targets must be float32, got {inputs.dtype} and {targets.dtype}")
    if inputs.shape != (meta["num_samples"], width):
        raise ValueError(f"inputs have shape {inputs.shape}, meta says ({meta['num_samples']}, {width})")
    if targets.shape != (meta["num_samples"], BLOCK_SIZES[meta["output_block"]]):
        raise ValueError(f"targets have shape {targets.shape}, meta says ({meta['num_samples']}, "
                         f"{BLOCK_SIZES[meta['output_block']]})")
    bad = ~(np.all(np.isfinite(inputs), axis=1) & np.all(np.isfinite(targets), axis=1))
    if bad.any():
        raise ValueError(f"{int(bad.sum())} samples of the {meta['kind']} dataset are not finite "
                         f"(first: {int(np.argmax(bad))})")


def _arm_meta(p):
    return {"integrator": p.integrator, "substeps": int(p.substeps), "physics_dt_s": float(p.physics_dt_s),
            "dtype": str(np.dtype(p.dtype)),
            "reference_posture_rad": np.asarray(p.reference_posture_rad, np.float64).tolist()}


def _make(kind, blocks, output_block, inputs, targets, params, p):
    inputs = np.asarray(jnp.concatenate([jnp.asarray(inputs[b], jnp.float32) for b in blocks], axis=-1))
    targets = np.asarray(targets, np.float32)
    meta = {"kind": kind, "format_version": FORMAT_VERSION, "input_blocks": list(blocks),
            "output_block": output_block, "num_samples": int(inputs.shape[0]), "params": params,
            "arm": _arm_meta(p)}
    dataset = Dataset(inputs, targets, meta)
    _check(dataset)
    json.dumps(meta, allow_nan=False)
    return dataset


def _traced_gains(p, gains):
    return reference.Gains(*(jnp.asarray(g, p.dtype) for g in gains))


def _check_positive_int(name, value, minimum=1):
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")


def _check_fraction(name, value, open_zero=False):
    if not (isinstance(value, (int, float)) and (0.0 < value if open_zero else 0.0 <= value) and value <= 1.0):
        raise ValueError(f"{name} must be in {'(0' if open_zero else '[0'}, 1], got {value!r}")


def _check_blocks(input_blocks):
    bad = [b for b in input_blocks if b not in AA_INPUT_BLOCKS]
    if bad or not input_blocks:
        raise ValueError(f"input_blocks must be names from {AA_INPUT_BLOCKS}, got {list(input_blocks)}")
    return tuple(input_blocks)


# ---------------------------------------------------------------------------------------------------------
# The builders' settings as config tables (the `datasets` keys of the reach and table1 kinds); their defaults
# are the builders' (below)
# ---------------------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class PositionAngleSetConfig:
    """`position_angle_paper` (paper III.A)."""

    n_targets: int = option(31, "targets spread over the reach space (the paper's 31)", low=1)
    steps: int = option(200, "samples along the track to each target (the paper's 200)", low=1)
    max_step_deg: float = option(5.0, "largest joint rotation per step, deg", low=0.0, low_open=True)
    damping_m: float = option(reference.DLS_DAMPING_M, "damping lambda of the damped least-squares label, m",
                              low=0.0, low_open=True)
    noise_deg: float = option(1.0, "standard deviation of the noise added to each applied step, deg", low=0.0)
    range_fraction: float = option(0.7, "targets from the middle fraction of each joint's range", low=0.0,
                                   high=1.0, low_open=True)
    seed: int = option(0, "seed of the targets and the noise", low=0)


@dataclasses.dataclass(frozen=True)
class AngleActivationWorkingSetConfig:
    """`angle_activation_working` (classical PD + static-optimisation labels)."""

    n_random: int = option(10_000, "random arm states", low=0)
    n_loop: int = option(5_000, "states visited by the reference controller (rounded up to whole reaches)",
                         low=0)
    loop_steps: int = option(60, "control steps of each reference reach", low=1)
    range_fraction: float = option(0.9, "random postures from the middle fraction of each joint's range",
                                   low=0.0, high=1.0, low_open=True)
    loop_range_fraction: float = option(0.7, "starts and targets of the reference reaches, same meaning",
                                        low=0.0, high=1.0, low_open=True)
    max_speed_rad_s: float = option(1.0, "random joint speeds uniform in +-this, rad/s", low=0.0)
    near_rest_fraction: float = option(0.5, "fraction of random states whose speeds are scaled down", low=0.0,
                                       high=1.0)
    near_rest_scale: float = option(0.05, "the scale of those near-rest speeds", low=0.0)
    activation_max: float = option(0.2, "random activations uniform in [0, this]", low=0.0, high=1.0)
    max_step_deg: float = option(5.0, "largest commanded joint rotation, deg", low=0.0, low_open=True)
    dls_fraction: float = option(0.5, "fraction of commands that are DLS steps towards random targets",
                                 low=0.0, high=1.0)
    small_fraction: float = option(0.3, "fraction of the other (uniform) commands scaled down", low=0.0, high=1.0)
    small_scale: float = option(0.1, "the scale of those small commands", low=0.0)
    seed: int = option(0, "seed of states and commands", low=0)


@dataclasses.dataclass(frozen=True)
class AngleActivationPaperSetConfig:
    """`angle_activation_paper` (paper III.B: the 3^9 excitation grid)."""

    levels: tuple[float, ...] = option([0.0, 0.5, 1.0], "excitation levels per muscle, as fractions of its "
                                       "calibrated max (the paper's 0, 0.5 max, max)", low=0.0, high=1.0)
    max_step_deg: float = option(5.0, "the calibration: max rotates a joint this far in one step from rest, deg",
                                 low=0.0, low_open=True)
    states: str = option("workspace", "where each combination is applied: random states over the workspace, "
                         "or the literal reading (reference posture, at rest)", choices=("workspace", "rest"))
    range_fraction: float = option(0.9, "workspace states: postures from the middle fraction of the range",
                                   low=0.0, high=1.0, low_open=True)
    max_speed_rad_s: float = option(1.0, "workspace states: joint speeds uniform in +-this, rad/s", low=0.0)
    near_rest_fraction: float = option(0.5, "workspace states: fraction with speeds scaled down", low=0.0,
                                       high=1.0)
    near_rest_scale: float = option(0.05, "workspace states: the scale of those speeds", low=0.0)
    repeats: int = option(1, "copies of the grid (each on other random states)", low=1)
    seed: int = option(0, "seed of the states", low=0)


@dataclasses.dataclass(frozen=True)
class ClosedLoopReachSetConfig:
    """`closed_loop_reaches` (the reaches of a closed-loop fitness)."""

    n_long: int = option(6, "reaches from the reference posture to random targets", low=0)
    n_short: int = option(10, "short reaches from random postures (final approach and hold)", low=0)
    range_fraction: float = option(0.7, "postures from the middle fraction of each joint's range", low=0.0,
                                   high=1.0, low_open=True)
    short_rotation_deg: float = option(8.0, "short reaches: target posture within +-this of the start, deg",
                                       low=0.0)
    short_speed_rad_s: float = option(0.5, "short reaches: start speeds uniform in +-this, rad/s", low=0.0)
    seed: int = option(999, "seed (differs from the held-out targets')", low=0)


@dataclasses.dataclass(frozen=True)
class PositionActivationSetConfig:
    """`position_activation` (Table I's set)."""

    n_targets: int = option(10, "targets spread over the reach space (the paper's 10)", low=1)
    range_fraction: float = option(0.7, "targets from the middle fraction of each joint's range", low=0.0,
                                   high=1.0, low_open=True)
    activation_floor: float = option(0.05, "co-contraction floor of the static optimisation", low=0.0, high=1.0)
    regularisation: float = option(1e-3, "regularisation of the static optimisation", low=0.0)
    iterations: int = option(2000, "iterations of the static optimisation", low=1)
    seed: int = option(1, "seed of the targets", low=0)


_PA_SET, _AA_WORKING_SET = PositionAngleSetConfig(), AngleActivationWorkingSetConfig()
_AA_PAPER_SET, _REACH_SET = AngleActivationPaperSetConfig(), ClosedLoopReachSetConfig()
_PACT_SET = PositionActivationSetConfig()


# ---------------------------------------------------------------------------------------------------------
# Position-Angle (paper III.A)
# ---------------------------------------------------------------------------------------------------------


def position_angle_paper(p, *, n_targets=_PA_SET.n_targets, steps=_PA_SET.steps, max_step_deg=_PA_SET.max_step_deg,
                         damping_m=_PA_SET.damping_m, noise_deg=_PA_SET.noise_deg,
                         range_fraction=_PA_SET.range_fraction, start_theta_rad=None, seed=_PA_SET.seed) -> Dataset:
    """The paper's Position-Angle set: n_targets x steps samples (module docstring).

    start_theta_rad: the initial posture of every track (default: the reference posture). Targets:
    `jaxarm.spread_targets(p, n_targets, range_fraction, seed)`; noise: N(0, noise_deg) per joint and step.
    """
    _check_positive_int("n_targets", n_targets)
    _check_positive_int("steps", steps)
    _check_fraction("range_fraction", range_fraction, open_zero=True)
    if not max_step_deg > 0 or not noise_deg >= 0:
        raise ValueError(f"max_step_deg must be > 0 and noise_deg >= 0, got {max_step_deg}, {noise_deg}")
    targets, _ = spread_targets(p, n_targets, float(range_fraction), int(seed), 4096)
    start = p.reference_posture_rad if start_theta_rad is None else jnp.asarray(start_theta_rad, p.dtype)
    max_step = math.radians(max_step_deg)
    noise = math.radians(noise_deg) * jax.random.normal(jax.random.PRNGKey(seed), (n_targets, steps, 3), p.dtype)
    theta, rel, labels = _tracks(p, start, targets, noise, jnp.asarray(max_step, p.dtype),
                                 jnp.asarray(damping_m, p.dtype))
    params = dict(n_targets=n_targets, steps=steps, max_step_deg=float(max_step_deg), damping_m=float(damping_m),
                  noise_deg=float(noise_deg), range_fraction=float(range_fraction),
                  start_theta_rad=np.asarray(start, np.float64).tolist(), seed=int(seed),
                  targets_m=np.asarray(targets, np.float64).tolist())
    return _make("position_angle_paper", ("theta", "target_rel"), "dtheta",
                 {"theta": theta.reshape(-1, 3), "target_rel": rel.reshape(-1, 2)}, labels.reshape(-1, 3), params, p)


@jax.jit
def _tracks(p, start, targets, noise, max_step, damping_m):
    """(theta, target - hand, clean DLS label) along noisy DLS tracks: fields (targets, steps, ...)."""
    lower, upper = jaxarm.joint_limits(p)

    def track(target, track_noise):
        def one(theta, step_noise):
            label = reference.dls_step(p, theta, target, max_step, damping_m)
            applied = jnp.clip(label + step_noise, -max_step, max_step)
            sample = (theta, target - jaxarm.endpoint(p, theta), label)
            return jnp.clip(theta + applied, lower, upper), sample

        return jax.lax.scan(one, start, track_noise)[1]

    return jax.vmap(track)(targets, noise)


# ---------------------------------------------------------------------------------------------------------
# Angle-Activation (paper III.B and the working design)
# ---------------------------------------------------------------------------------------------------------


def calibrate_max_excitation(p, max_step_deg=5.0, iterations=30, state=None):
    """Per-muscle "max" excitation (9,) (paper III.B): the excitation of that muscle alone that rotates the
    joint it moves most by max_step_deg in one control step, from `state` (default: rest at the reference
    posture, a = 0), by bisection on [0, 1] (1 if even full excitation rotates less)."""
    state = jaxarm.rest_state(p) if state is None else state
    return np.asarray(_calibrate(p, state, jnp.asarray(math.radians(max_step_deg), p.dtype), iterations), np.float64)


@functools.partial(jax.jit, static_argnums=(3,))
def _calibrate(p, state, target, iterations):
    def rotation(muscle, level):
        excitation = jnp.zeros(9, p.dtype).at[muscle].set(level)
        return jnp.max(jnp.abs(jaxarm.control_step(p, state, excitation).theta - state.theta))

    def bisect(muscle):
        def halve(bounds, _):
            low, high = bounds
            mid = 0.5 * (low + high)
            above = rotation(muscle, mid) >= target
            return (jnp.where(above, low, mid), jnp.where(above, mid, high)), None

        (_, high), _ = jax.lax.scan(halve, (jnp.zeros((), p.dtype), jnp.ones((), p.dtype)), None, length=iterations)
        return jnp.where(rotation(muscle, jnp.ones((), p.dtype)) >= target, high, 1.0)

    return jax.vmap(bisect)(jnp.arange(9))


def _sample_states(p, key, n, range_fraction, max_speed_rad_s, near_rest_fraction, near_rest_scale, activation_max):
    """n random arm states: theta uniform in the middle range_fraction of the range of motion, omega
    uniform in +-max_speed (a near_rest_fraction of them scaled by near_rest_scale), activation uniform
    in [0, activation_max] (per muscle, broadcast)."""
    k_theta, k_omega, k_rest, k_act = jax.random.split(key, 4)
    lower, upper = jaxarm.posture_bounds(p, range_fraction)
    theta = jax.random.uniform(k_theta, (n, 3), p.dtype, lower, upper)
    omega = jax.random.uniform(k_omega, (n, 3), p.dtype, -max_speed_rad_s, max_speed_rad_s)
    omega = omega * jnp.where(jax.random.uniform(k_rest, (n, 1)) < near_rest_fraction, near_rest_scale, 1.0)
    activation = jax.random.uniform(k_act, (n, 9), p.dtype) * jnp.asarray(activation_max, p.dtype)
    return jaxarm.ArmState(theta, omega, activation)


def angle_activation_paper(p, *, levels=_AA_PAPER_SET.levels, max_excitation=None,
                           max_step_deg=_AA_PAPER_SET.max_step_deg, states=_AA_PAPER_SET.states,
                           range_fraction=_AA_PAPER_SET.range_fraction, max_speed_rad_s=_AA_PAPER_SET.max_speed_rad_s,
                           near_rest_fraction=_AA_PAPER_SET.near_rest_fraction,
                           near_rest_scale=_AA_PAPER_SET.near_rest_scale, repeats=_AA_PAPER_SET.repeats,
                           input_blocks=PAPER_AA_INPUTS, seed=_AA_PAPER_SET.seed) -> Dataset:
    """The paper's Angle-Activation set: every combination of `levels` x max for the nine muscles
    (3^9 = 19,683 with the default levels), `repeats` times, one control step each (module docstring).

    max_excitation: 9 per-muscle maxima; None calibrates them (`calibrate_max_excitation`, max_step_deg).
    states: "workspace" (random states, see `_sample_states`; activation uniform in [0, max]) or "rest".
    """
    levels = tuple(float(v) for v in levels)
    if not levels or not all(0.0 <= v <= 1.0 for v in levels):
        raise ValueError(f"levels must be fractions of max in [0, 1], got {levels}")
    if states not in ("workspace", "rest"):
        raise ValueError(f"states must be 'workspace' or 'rest', got {states!r}")
    _check_positive_int("repeats", repeats)
    _check_fraction("range_fraction", range_fraction, open_zero=True)
    _check_fraction("near_rest_fraction", near_rest_fraction)
    input_blocks = _check_blocks(input_blocks)
    if max_excitation is None:
        max_excitation = calibrate_max_excitation(p, max_step_deg)
    max_excitation = np.broadcast_to(np.asarray(max_excitation, np.float64), (9,))
    if not np.all((max_excitation > 0) & (max_excitation <= 1)):
        raise ValueError(f"max_excitation must be 9 values in (0, 1], got {max_excitation.tolist()}")
    grid = np.array(list(itertools.product(levels, repeat=9)), np.float64) * max_excitation
    excitations = jnp.asarray(np.tile(grid, (repeats, 1)), p.dtype)
    n = excitations.shape[0]
    if states == "rest":
        start = jaxarm.ArmState(jnp.broadcast_to(p.reference_posture_rad, (n, 3)), jnp.zeros((n, 3), p.dtype),
                                jnp.zeros((n, 9), p.dtype))
    else:
        start = _sample_states(p, jax.random.PRNGKey(seed), n, range_fraction, max_speed_rad_s, near_rest_fraction,
                               near_rest_scale, max_excitation)
    after = _control_steps(p, start, excitations)
    blocks = _observation_blocks(p, start, jnp.zeros((n, 9), p.dtype), after.theta - start.theta)
    params = dict(levels=list(levels), max_excitation=max_excitation.tolist(), max_step_deg=float(max_step_deg),
                  states=states, range_fraction=float(range_fraction), max_speed_rad_s=float(max_speed_rad_s),
                  near_rest_fraction=float(near_rest_fraction), near_rest_scale=float(near_rest_scale),
                  repeats=repeats, seed=int(seed))
    return _make("angle_activation_paper", input_blocks, "excitation", blocks, excitations, params, p)


def _loop_states(p, key, n_reaches, steps, range_fraction, gains, iterations):
    """States (before each step) and excitations of the reference controller reaching n_reaches random
    targets from random starts at rest: fields (n_reaches * steps, ...)."""
    k_start, k_target = jax.random.split(key)
    lower, upper = jaxarm.posture_bounds(p, range_fraction)
    starts = jax.random.uniform(k_start, (n_reaches, 3), p.dtype, lower, upper)
    targets, _ = sample_workspace(p, k_target, n_reaches, float(range_fraction))
    start = jaxarm.ArmState(starts, jnp.zeros((n_reaches, 3), p.dtype), jnp.zeros((n_reaches, 9), p.dtype))
    pa, aa = reference.reference_controller(p, gains, iterations=iterations)
    traj = run_reaches(p, pa, aa, start, targets, steps, epsilon_m=0.0)
    before = lambda field, initial: jnp.concatenate([initial[None], field[:-1]]).swapaxes(0, 1)
    state = jaxarm.ArmState(before(traj.theta, starts).reshape(-1, 3),
                            before(traj.omega, start.omega).reshape(-1, 3),
                            before(traj.activation, start.activation).reshape(-1, 9))
    previous = before(traj.excitation, jnp.zeros((n_reaches, 9), p.dtype)).reshape(-1, 9)
    return state, previous


def _commands(p, key, theta, max_step, dls_fraction, small_fraction, small_scale, range_fraction, damping_m):
    """One command per posture: a DLS step towards a random reachable target (dls_fraction), else uniform
    in the +-max_step box, a small_fraction of those scaled by small_scale."""
    n = theta.shape[0]
    k_target, k_box, k_kind, k_small = jax.random.split(key, 4)
    targets, _ = sample_workspace(p, k_target, n, float(range_fraction))
    dls = _dls_steps(p, theta, targets, jnp.asarray(max_step, p.dtype), jnp.asarray(damping_m, p.dtype))
    box = jax.random.uniform(k_box, (n, 3), p.dtype, -max_step, max_step)
    box = box * jnp.where(jax.random.uniform(k_small, (n, 1)) < small_fraction, small_scale, 1.0)
    return jnp.where(jax.random.uniform(k_kind, (n, 1)) < dls_fraction, dls, box)


def angle_activation_working(p, *, n_random=_AA_WORKING_SET.n_random, n_loop=_AA_WORKING_SET.n_loop,
                             loop_steps=_AA_WORKING_SET.loop_steps, range_fraction=_AA_WORKING_SET.range_fraction,
                             loop_range_fraction=_AA_WORKING_SET.loop_range_fraction,
                             max_speed_rad_s=_AA_WORKING_SET.max_speed_rad_s,
                             near_rest_fraction=_AA_WORKING_SET.near_rest_fraction,
                             near_rest_scale=_AA_WORKING_SET.near_rest_scale,
                             activation_max=_AA_WORKING_SET.activation_max, max_step_deg=_AA_WORKING_SET.max_step_deg,
                             dls_fraction=_AA_WORKING_SET.dls_fraction, small_fraction=_AA_WORKING_SET.small_fraction,
                             small_scale=_AA_WORKING_SET.small_scale, damping_m=reference.DLS_DAMPING_M,
                             gains=reference.DEFAULT_GAINS, iterations=reference.DEFAULT_ITERATIONS,
                             input_blocks=AA_INPUT_BLOCKS, seed=_AA_WORKING_SET.seed) -> Dataset:
    """The working design's Angle-Activation set: classical PD + static-optimisation labels at
    n_random + n_loop states (module docstring). n_loop is rounded up to whole reaches of loop_steps.

    Random states use range_fraction / max_speed_rad_s / near_rest_* / activation_max (previous
    excitation = activation); loop states come from reaches between random postures and targets of the
    middle loop_range_fraction. gains / iterations: the teacher's (`experiments.reference.Gains`).
    """
    _check_positive_int("n_random", n_random, 0)
    _check_positive_int("n_loop", n_loop, 0)
    _check_positive_int("loop_steps", loop_steps)
    if n_random + n_loop < 1:
        raise ValueError("n_random + n_loop must be >= 1")
    for name, value in (("range_fraction", range_fraction), ("loop_range_fraction", loop_range_fraction)):
        _check_fraction(name, value, open_zero=True)
    for name, value in (("near_rest_fraction", near_rest_fraction), ("dls_fraction", dls_fraction),
                        ("small_fraction", small_fraction)):
        _check_fraction(name, value)
    input_blocks = _check_blocks(input_blocks)
    gains = reference.Gains(*gains)
    k_random, k_loop, k_command = jax.random.split(jax.random.PRNGKey(seed), 3)
    random = _sample_states(p, k_random, n_random, range_fraction, max_speed_rad_s, near_rest_fraction,
                            near_rest_scale, activation_max)
    parts = [(random, random.activation)]
    n_reaches = -(-n_loop // loop_steps)
    if n_reaches:
        parts.append(_loop_states(p, k_loop, n_reaches, loop_steps, loop_range_fraction, gains, iterations))
    states = jaxarm.ArmState(*(jnp.concatenate([s[i] for s, _ in parts]) for i in range(3)))
    previous = jnp.concatenate([prev for _, prev in parts])
    max_step = math.radians(max_step_deg)
    dtheta = _commands(p, k_command, states.theta, max_step, dls_fraction, small_fraction, small_scale,
                       loop_range_fraction, damping_m)
    labels = _teacher(p, states.theta, states.omega, dtheta, _traced_gains(p, gains), int(iterations))
    blocks = _observation_blocks(p, states, previous, dtheta)
    params = dict(n_random=n_random, n_loop=n_loop, loop_reaches=n_reaches, loop_steps=loop_steps,
                  range_fraction=float(range_fraction), loop_range_fraction=float(loop_range_fraction),
                  max_speed_rad_s=float(max_speed_rad_s), near_rest_fraction=float(near_rest_fraction),
                  near_rest_scale=float(near_rest_scale), activation_max=float(activation_max),
                  max_step_deg=float(max_step_deg), dls_fraction=float(dls_fraction),
                  small_fraction=float(small_fraction), small_scale=float(small_scale), damping_m=float(damping_m),
                  gains={k: float(v) for k, v in gains._asdict().items()}, iterations=int(iterations),
                  seed=int(seed))
    return _make("angle_activation_working", input_blocks, "excitation", blocks, labels, params, p)


# ---------------------------------------------------------------------------------------------------------
# Closed-loop reaches (the training "set" of a closed-loop fitness)
# ---------------------------------------------------------------------------------------------------------


def closed_loop_reaches(p, *, n_long=_REACH_SET.n_long, n_short=_REACH_SET.n_short,
                        range_fraction=_REACH_SET.range_fraction, short_rotation_deg=_REACH_SET.short_rotation_deg,
                        short_speed_rad_s=_REACH_SET.short_speed_rad_s, seed=_REACH_SET.seed) -> Dataset:
    """Start states and targets of the reaches a closed-loop fitness drives the arm through
    (`experiments.tasks.ClosedLoopTask.from_dataset`): inputs theta (3) rad and omega (3) rad/s of the start
    (activation 0), targets the target (x, y) in m; n_long + n_short reaches.

    Long reaches: from rest at the reference posture to the hands of random postures (uniform in the
    middle range_fraction of the range of motion). Short reaches: from random postures to the hand of that
    posture rotated by U(+-short_rotation_deg) per joint (the final approach and hold, where the last
    millimetres are decided), starting with joint velocities U(+-short_speed_rad_s) (0: at rest; > 0 asks
    the controller to brake, i.e. to be damped). Seeded; the default seed differs from the held-out set's.
    """
    _check_positive_int("n_long", n_long, 0)
    _check_positive_int("n_short", n_short, 0)
    if n_long + n_short < 1:
        raise ValueError("n_long + n_short must be >= 1")
    _check_fraction("range_fraction", range_fraction, open_zero=True)
    if not short_rotation_deg >= 0 or not short_speed_rad_s >= 0:
        raise ValueError(f"short_rotation_deg and short_speed_rad_s must be >= 0, got {short_rotation_deg}, "
                         f"{short_speed_rad_s}")
    k_long, k_start, k_offset, k_speed = jax.random.split(jax.random.PRNGKey(seed), 4)
    lower, upper = jaxarm.posture_bounds(p, range_fraction)
    long_theta = jax.random.uniform(k_long, (n_long, 3), p.dtype, lower, upper)
    start_theta = jax.random.uniform(k_start, (n_short, 3), p.dtype, lower, upper)
    offset = math.radians(short_rotation_deg) * jax.random.uniform(k_offset, (n_short, 3), p.dtype, -1.0, 1.0)
    lower_rom, upper_rom = jaxarm.joint_limits(p)
    target_theta = jnp.concatenate([long_theta, jnp.clip(start_theta + offset, lower_rom, upper_rom)])
    targets = _endpoints(p, target_theta)
    theta = jnp.concatenate([jnp.broadcast_to(p.reference_posture_rad, (n_long, 3)), start_theta])
    speed = short_speed_rad_s * jax.random.uniform(k_speed, (n_short, 3), p.dtype, -1.0, 1.0)
    omega = jnp.concatenate([jnp.zeros((n_long, 3), p.dtype), speed])
    params = dict(n_long=n_long, n_short=n_short, range_fraction=float(range_fraction),
                  short_rotation_deg=float(short_rotation_deg), short_speed_rad_s=float(short_speed_rad_s),
                  seed=int(seed))
    return _make("closed_loop_reaches", ("theta", "omega"), "target", {"theta": theta, "omega": omega}, targets,
                 params, p)


# ---------------------------------------------------------------------------------------------------------
# Position-Activation (Table I)
# ---------------------------------------------------------------------------------------------------------


def position_activation(p, *, n_targets=_PACT_SET.n_targets, range_fraction=_PACT_SET.range_fraction,
                        activation_floor=_PACT_SET.activation_floor, regularisation=_PACT_SET.regularisation,
                        iterations=_PACT_SET.iterations, seed=_PACT_SET.seed) -> Dataset:
    """Table I's set: n_targets spread targets (x, y) -> the nine activations that hold the hand there
    (module docstring). Targets: `jaxarm.spread_targets(p, n_targets, range_fraction, seed)`."""
    _check_positive_int("n_targets", n_targets)
    _check_fraction("range_fraction", range_fraction, open_zero=True)
    if not 0.0 <= activation_floor < 1.0:
        raise ValueError(f"activation_floor must be in [0, 1), got {activation_floor!r}")
    hands, postures = spread_targets(p, n_targets, float(range_fraction), int(seed), 4096)
    gains = _traced_gains(p, reference.Gains(0.0, 0.0, activation_floor, regularisation))
    zeros = jnp.zeros((n_targets, 3), p.dtype)
    activations = _teacher(p, postures, zeros, zeros, gains, int(iterations))
    params = dict(n_targets=n_targets, range_fraction=float(range_fraction), activation_floor=float(activation_floor),
                  regularisation=float(regularisation), iterations=int(iterations), seed=int(seed),
                  postures_rad=np.asarray(postures, np.float64).tolist())
    return _make("position_activation", ("target",), "excitation", {"target": hands}, activations, params, p)

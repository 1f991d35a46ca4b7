"""Input and output scaling of the two neurocontrollers: physical quantities <-> network units.

Networks see inputs of order one and produce outputs of order one; the same scaling is used to train them
(on a `experiments.datasets.Dataset`, whose columns are physical) and to run them in the closed loop (on an
`experiments.control.Observation`), so the two cannot drift apart.

Input blocks (name: size, physical unit -> network unit):

- theta: 3, rad -> 2 (theta - lower) / (upper - lower) - 1 over the joint range of motion (-1 .. 1)
- omega: 3, rad/s -> omega / omega_scale_rad_s
- activation, previous_excitation: 9 each -> value / excitation_scale (per muscle)
- fiber_length: 9, l_M / l_opt -> (l - fiber_length_center) / fiber_length_range
- fiber_velocity: 9, v_M / v_max -> v / fiber_velocity_scale
- dtheta: 3, rad -> dtheta / max_step_rad (-1 .. 1)
- fiber_length_change: 9, the command in muscle coordinates: l(theta + dtheta) - l(theta) in l_opt
  (from the arm's geometry, the paper's eq. (1)) -> / fiber_length_change_scale; negative = the muscle
  must shorten. Computed from theta and dtheta, so datasets need not store it.
- target_rel: 2, m -> "linear": rel / target_scale_m; "saturating": rel / max(|rel|, target_scale_m), i.e.
  linear within target_scale_m of the hand and a unit direction beyond, which matches the damped
  least-squares step: proportional near the target, saturated at max_step_rad far from it. The
  Position-Angle features can give it in several frames (`target_frames`): "base" (the paper's (x, y)
  relative to the endpoint, in the shoulder frame), "upper_arm", "forearm", "hand" (the same vector seen
  from each link, i.e. rotated by minus that link's absolute angle). In the link frames the
  Jacobian-transpose step is linear: dtheta_j = sum_{k >= j} L_k (rel in frame k)_y.

Outputs: Position-Angle dtheta = max_step_rad * clip(y, -1, 1) (rad; the paper's +-5 deg per step);
Angle-Activation excitation = clip(excitation_scale * y, 0, 1) per muscle (so y = 1 is the muscle's scale,
by default the paper's calibrated "max": the excitation that rotates a joint by max_step_rad in one step).
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

import jaxarm
from experiments.runfolder import read_json, write_json
from experiments.schema import ConfigError, join, option

BLOCK_SIZES = {
    "theta": 3, "omega": 3, "activation": 9, "previous_excitation": 9, "fiber_length": 9,
    "fiber_velocity": 9, "dtheta": 3, "target_rel": 2, "hand": 2, "target": 2, "excitation": 9,
    "fiber_length_change": 9,
}
PAPER_AA_INPUTS = ("fiber_length", "fiber_velocity", "dtheta")  # the paper's 21 inputs (Fig. 7)
AA_INPUT_BLOCKS = ("theta", "omega", "activation", "previous_excitation", "fiber_length", "fiber_velocity",
                   "dtheta")  # what Angle-Activation datasets store
DERIVED_BLOCKS = {"fiber_length_change": ("theta", "dtheta")}  # computed by the features from these
TARGET_TRANSFORMS = ("linear", "saturating")
TARGET_FRAMES = ("base", "upper_arm", "forearm", "hand")
# The recommended inputs (experiments.tasks): the Position-Angle net sees the target offset from the three links
# (the Jacobian-transpose step is linear in it, so NEAT's minimal genome already steers well); the working
# Angle-Activation net the command and the state in muscle coordinates (commanded fibre-length change, fibre
# velocities).
PA_TARGET_FRAMES = ("upper_arm", "forearm", "hand")
AA_INPUTS = ("fiber_length_change", "fiber_velocity")


# ---------------------------------------------------------------------------------------------------------
# Config tables (the `features` key of a controller)
# ---------------------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class PositionAngleFeaturesConfig:
    """The config table of `PositionAngleFeatures` (its defaults are `for_arm`'s)."""

    max_step_deg: float = option(5.0, "output scale: the largest joint rotation per step, deg", low=0.0,
                                 low_open=True)
    target_scale_m: float = option(0.05, "target input scale, m", low=0.0, low_open=True)
    target_transform: str = option("saturating", "target input: linear, or linear within target_scale_m and "
                                   "a unit direction beyond", choices=TARGET_TRANSFORMS)
    target_frames: tuple[str, ...] = option(["base"], "frames the target vector is given in (base = the "
                                            "paper's (x, y) relative to the hand)", choices=TARGET_FRAMES)

    def check(self, path):
        if not self.target_frames or len(set(self.target_frames)) != len(self.target_frames):
            raise ConfigError(f"{join(path, 'target_frames')}: must be distinct names, got {list(self.target_frames)}")

    @property
    def num_inputs(self):
        return 3 + 2 * len(self.target_frames)


EXCITATION_SCALES = ("inertial", "calibrated", "unit")


@dataclasses.dataclass(frozen=True)
class AngleActivationFeaturesConfig:
    """The config table of `AngleActivationFeatures` (its defaults are `for_arm`'s)."""

    inputs: tuple[str, ...] = option(list(AA_INPUTS), "input blocks, in order",
                                     choices=AA_INPUT_BLOCKS + tuple(DERIVED_BLOCKS))
    excitation_scale: str = option("inertial", "per-muscle output scale: inertial (same joint acceleration for "
                                   "every muscle), calibrated (the paper's max), unit (1)",
                                   choices=EXCITATION_SCALES)
    inertial_acceleration_rad_s2: float = option(20.0, "inertial scale: the joint acceleration of one unit of "
                                                 "output, rad/s^2", low=0.0, low_open=True)
    max_step_deg: float = option(5.0, "dtheta input scale (and the calibration's rotation), deg", low=0.0,
                                 low_open=True)
    omega_scale_rad_s: float = option(2.0, "omega input scale, rad/s", low=0.0, low_open=True)
    fiber_length_range: float = option(0.35, "fiber_length input scale, l_opt", low=0.0, low_open=True)
    fiber_velocity_scale: float = option(0.05, "fiber_velocity input scale, v_max", low=0.0, low_open=True)
    fiber_length_change_scale: float = option(0.02, "fiber_length_change input scale, l_opt", low=0.0,
                                              low_open=True)

    def check(self, path):
        where = join(path, "inputs")
        if not self.inputs or len(set(self.inputs)) != len(self.inputs):
            raise ConfigError(f"{where}: must be distinct block names, got {list(self.inputs)}")
        if "dtheta" not in self.inputs and "fiber_length_change" not in self.inputs:
            raise ConfigError(f"{where}: must include dtheta or fiber_length_change (the commanded rotation)")

    @property
    def num_inputs(self):
        return sum(BLOCK_SIZES[b] for b in self.inputs)


_AA = AngleActivationFeaturesConfig  # its defaults are AngleActivationFeatures.for_arm's


# ---------------------------------------------------------------------------------------------------------
# The scalings
# ---------------------------------------------------------------------------------------------------------


def _floats(values, size, name):
    values = tuple(float(v) for v in np.broadcast_to(np.asarray(values, np.float64), (size,)))
    if not all(math.isfinite(v) for v in values):
        raise ValueError(f"{name} must be finite, got {values}")
    return values


def block_columns(blocks) -> dict:
    """{block: slice of its columns} for blocks laid out one after another in `blocks` order."""
    columns, start = {}, 0
    for name in blocks:
        if name not in BLOCK_SIZES:
            raise ValueError(f"unknown block {name!r}; known: {', '.join(BLOCK_SIZES)}")
        columns[name] = slice(start, start + BLOCK_SIZES[name])
        start += BLOCK_SIZES[name]
    return columns


def dataset_blocks(dataset, blocks):
    """{block: (S, size) array} of `dataset.inputs` for every name in `blocks` (meta["input_blocks"] says
    which columns hold what); a clear error when the dataset lacks a block."""
    layout = block_columns(dataset.meta["input_blocks"])
    missing = [b for b in blocks if b not in layout]
    if missing:
        raise ValueError(f"the dataset ({dataset.meta.get('kind')}) has no {missing[0]!r} inputs; it has "
                         f"{list(layout)}")
    return {b: dataset.inputs[:, layout[b]] for b in blocks}


def _theta_unit(theta, lower, upper):
    lower, upper = jnp.asarray(lower), jnp.asarray(upper)
    return 2.0 * (theta - lower) / (upper - lower) - 1.0


@dataclasses.dataclass(frozen=True)
class PositionAngleFeatures:
    """Scaling of the Position-Angle network: inputs (theta, target_rel in each of `target_frames`) ->
    3 + 2 x frames (5 for the paper's base frame), outputs dtheta -> 3.

    Build with `for_arm(p, ...)` (takes the range of motion from the arm). Hashable: it is the static
    config of the network's `Policy`.
    """

    theta_lower_rad: tuple
    theta_upper_rad: tuple
    max_step_rad: float = math.radians(5.0)
    target_scale_m: float = 0.05
    target_transform: str = "saturating"
    target_frames: tuple = ("base",)

    num_outputs = 3

    def __post_init__(self):
        if self.target_transform not in TARGET_TRANSFORMS:
            raise ValueError(f"target_transform must be one of {TARGET_TRANSFORMS}, got {self.target_transform!r}")
        if not self.target_scale_m > 0 or not self.max_step_rad > 0:
            raise ValueError("target_scale_m and max_step_rad must be > 0")
        bad = [f for f in self.target_frames if f not in TARGET_FRAMES]
        if bad or not self.target_frames or len(set(self.target_frames)) != len(self.target_frames):
            raise ValueError(f"target_frames must be distinct names from {TARGET_FRAMES}, got {self.target_frames}")

    @property
    def num_inputs(self):
        return 3 + 2 * len(self.target_frames)

    @classmethod
    def for_arm(cls, p, max_step_deg=PositionAngleFeaturesConfig.max_step_deg,
                target_scale_m=PositionAngleFeaturesConfig.target_scale_m,
                target_transform=PositionAngleFeaturesConfig.target_transform, target_frames=("base",)):
        return cls(_floats(p.joint_lower_rad, 3, "theta_lower_rad"), _floats(p.joint_upper_rad, 3, "theta_upper_rad"),
                   math.radians(max_step_deg), float(target_scale_m), target_transform, tuple(target_frames))

    def encode_arrays(self, theta, target_rel):
        """Network inputs (..., num_inputs) from theta (..., 3) rad and target_rel (..., 2) m."""
        rel = jnp.asarray(target_rel, jnp.float32)
        theta = jnp.asarray(theta, jnp.float32)
        if self.target_transform == "linear":
            rel = rel / self.target_scale_m
        else:
            rel = rel / jnp.maximum(jnp.linalg.norm(rel, axis=-1, keepdims=True), self.target_scale_m)
        link_angles = jnp.cumsum(theta, axis=-1)
        parts = [_theta_unit(theta, self.theta_lower_rad, self.theta_upper_rad)]
        for frame in self.target_frames:
            if frame == "base":
                parts.append(rel)
                continue
            angle = link_angles[..., TARGET_FRAMES.index(frame) - 1]
            cos, sin = jnp.cos(angle), jnp.sin(angle)
            parts.append(jnp.stack([cos * rel[..., 0] + sin * rel[..., 1], cos * rel[..., 1] - sin * rel[..., 0]], -1))
        return jnp.concatenate(parts, axis=-1)

    def encode(self, obs, p=None):
        return self.encode_arrays(obs.theta, obs.target_rel)

    def decode(self, y):
        """dtheta (rad) from network outputs y (..., 3)."""
        return self.max_step_rad * jnp.clip(y, -1.0, 1.0)

    def training_arrays(self, dataset, p=None):
        """(inputs (S, num_inputs), targets (S, 3)) in network units from a Position-Angle dataset."""
        blocks = dataset_blocks(dataset, ("theta", "target_rel"))
        return (np.asarray(self.encode_arrays(blocks["theta"], blocks["target_rel"])),
                np.asarray(dataset.targets / self.max_step_rad, np.float32))


@dataclasses.dataclass(frozen=True)
class AngleActivationFeatures:
    """Scaling of the Angle-Activation network: inputs = the blocks `inputs` (in that order), outputs the
    nine excitations. Build with `for_arm(p, ...)`. Hashable (a static `Policy` config)."""

    inputs: tuple
    theta_lower_rad: tuple
    theta_upper_rad: tuple
    excitation_scale: tuple  # (9,) per muscle
    max_step_rad: float = math.radians(5.0)
    omega_scale_rad_s: float = 2.0
    fiber_length_center: float = 0.9
    fiber_length_range: float = 0.35
    fiber_velocity_scale: float = 0.05
    fiber_length_change_scale: float = 0.02

    num_outputs = 9

    def __post_init__(self):
        known = AA_INPUT_BLOCKS + tuple(DERIVED_BLOCKS)
        bad = [b for b in self.inputs if b not in known]
        if bad or not self.inputs or len(set(self.inputs)) != len(self.inputs):
            raise ValueError(f"inputs must be distinct names from {known}, got {self.inputs}")
        if "dtheta" not in self.inputs and "fiber_length_change" not in self.inputs:
            raise ValueError("inputs must include 'dtheta' or 'fiber_length_change' (the commanded rotation)")
        if len(self.excitation_scale) != 9 or not all(s > 0 for s in self.excitation_scale):
            raise ValueError(f"excitation_scale must be 9 positive numbers, got {self.excitation_scale}")

    @property
    def num_inputs(self):
        return sum(BLOCK_SIZES[b] for b in self.inputs)

    @classmethod
    def for_arm(cls, p, inputs=AA_INPUTS, excitation_scale=1.0, max_step_deg=_AA.max_step_deg,
                omega_scale_rad_s=_AA.omega_scale_rad_s, fiber_length_range=_AA.fiber_length_range,
                fiber_velocity_scale=_AA.fiber_velocity_scale, fiber_length_change_scale=_AA.fiber_length_change_scale):
        """excitation_scale: a number or 9 numbers (e.g. `datasets.calibrate_max_excitation(p)`); the fibre
        length centre is the arm's operating point (l_M / l_opt at the reference posture)."""
        return cls(tuple(inputs), _floats(p.joint_lower_rad, 3, "theta_lower_rad"),
                   _floats(p.joint_upper_rad, 3, "theta_upper_rad"), _floats(excitation_scale, 9, "excitation_scale"),
                   math.radians(max_step_deg), float(omega_scale_rad_s), _reference_fiber_length(p),
                   float(fiber_length_range), float(fiber_velocity_scale), float(fiber_length_change_scale))

    @property
    def stored_blocks(self):
        """The physical blocks the inputs are computed from (derived blocks replaced by their sources)."""
        needed = []
        for block in self.inputs:
            for name in DERIVED_BLOCKS.get(block, (block,)):
                if name not in needed:
                    needed.append(name)
        return tuple(needed)

    def encode_values(self, values: dict, p=None):
        """Network inputs (..., I) from {block: physical array (..., size)} for every block of
        `stored_blocks`; `p` (the arm) is needed for fiber_length_change."""
        scale = jnp.asarray(self.excitation_scale, jnp.float32)
        parts = []
        for block in self.inputs:
            if block == "fiber_length_change":
                if p is None:
                    raise ValueError("the fiber_length_change input needs the arm params p")
                parts.append(fiber_length_change(p, values["theta"], values["dtheta"]) / self.fiber_length_change_scale)
                continue
            x = jnp.asarray(values[block], jnp.float32)
            if block == "theta":
                x = _theta_unit(x, self.theta_lower_rad, self.theta_upper_rad)
            elif block == "omega":
                x = x / self.omega_scale_rad_s
            elif block in ("activation", "previous_excitation"):
                x = x / scale
            elif block == "fiber_length":
                x = (x - self.fiber_length_center) / self.fiber_length_range
            elif block == "fiber_velocity":
                x = x / self.fiber_velocity_scale
            else:  # dtheta
                x = x / self.max_step_rad
            parts.append(x)
        return jnp.concatenate(parts, axis=-1)

    def encode(self, obs, dtheta, p=None):
        values = {b: dtheta if b == "dtheta" else getattr(obs, b) for b in self.stored_blocks}
        return self.encode_values(values, p)

    def decode(self, y):
        """Excitations (..., 9) in [0, 1] from network outputs y (..., 9)."""
        return jnp.clip(jnp.asarray(self.excitation_scale, jnp.float32) * y, 0.0, 1.0)

    def training_arrays(self, dataset, p=None):
        """(inputs (S, I), targets (S, 9)) in network units from an Angle-Activation dataset (`p`: the arm,
        needed for fiber_length_change)."""
        values = dataset_blocks(dataset, self.stored_blocks)
        return (np.asarray(self.encode_values(values, p)),
                np.asarray(dataset.targets / np.asarray(self.excitation_scale, np.float32), np.float32))


def to_dict(features) -> dict:
    """A JSON-serialisable dict of a `PositionAngleFeatures` or `AngleActivationFeatures` (with its "kind")."""
    kinds = {PositionAngleFeatures: "position_angle", AngleActivationFeatures: "angle_activation"}
    if type(features) not in kinds:
        raise TypeError(f"expected PositionAngleFeatures or AngleActivationFeatures, got {type(features).__name__}")
    values = {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(features).items()}
    return {"kind": kinds[type(features)], **values}


def from_dict(values: dict):
    """The features written by `to_dict`."""
    values = dict(values)
    kind = values.pop("kind", None)
    cls = {"position_angle": PositionAngleFeatures, "angle_activation": AngleActivationFeatures}.get(kind)
    if cls is None:
        raise ValueError(f"features kind must be 'position_angle' or 'angle_activation', got {kind!r}")
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - names)
    if unknown:
        raise ValueError(f"unknown {kind} features key {unknown[0]!r}")
    return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in values.items()})


def save(path, features) -> None:
    """Write `features` as JSON (`to_dict`), atomically."""
    write_json(path, to_dict(features))


def load(path):
    """The features `save` wrote."""
    return from_dict(read_json(path))


def inertial_excitation_scale(p, acceleration_rad_s2=AngleActivationFeaturesConfig.inertial_acceleration_rad_s2):
    """Per-muscle excitation scale (9,): the activation at which the muscle alone, at the reference posture
    and at rest, gives the joint it accelerates most an angular acceleration of acceleration_rad_s2
    (default 20 rad/s^2, about Kp x 5 deg of the reference controller), from its moment arm r_ij, its
    active force F_max f_L and the joint's inertia M_jj (ignoring the coupling between joints).

    Compared with the paper's calibrated "max" (5 deg in one step from rest), which is 1.4-6 times larger
    and most inflated for the light wrist muscles, this puts the excitations a feedback law needs on one
    scale for all nine muscles."""
    theta = p.reference_posture_rad
    arms = np.abs(np.asarray(jaxarm.moment_arms(p, theta), np.float64))
    gain = np.asarray(jaxarm.active_force_gain(p, theta, jnp.zeros(3, p.dtype)), np.float64)
    inertia = np.diag(np.asarray(jaxarm.mass_matrix(p, theta), np.float64))
    acceleration_per_activation = (arms * gain[:, None] / inertia[None, :]).max(axis=1)
    return np.minimum(acceleration_rad_s2 / acceleration_per_activation, 1.0)


def fiber_length_change(p, theta, dtheta):
    """l(theta + dtheta) - l(theta) (..., 9) in l_opt: the commanded rotation in muscle coordinates."""

    def one(q, dq):
        zero = jnp.zeros(3, p.dtype)
        return jaxarm.fiber_state(p, q + dq, zero)[0] - jaxarm.fiber_state(p, q, zero)[0]

    theta, dtheta = jnp.asarray(theta, p.dtype), jnp.asarray(dtheta, p.dtype)
    batch = theta.shape[:-1]
    flat = jax.vmap(one)(theta.reshape(-1, 3), jnp.broadcast_to(dtheta, theta.shape).reshape(-1, 3))
    return flat.reshape(*batch, 9).astype(jnp.float32)


def _reference_fiber_length(p):
    """l_M / l_opt of the muscles at the reference posture (the same for all: the arm's operating point)."""
    lengths, _ = jaxarm.fiber_state(p, p.reference_posture_rad, jnp.zeros(3, p.dtype))
    return float(np.mean(np.asarray(lengths)))

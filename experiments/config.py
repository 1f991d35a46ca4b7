"""Experiment configs: TOML files parsed into frozen, validated dataclasses (the schema below).

A config is a TOML file of nested tables. Every key has a default and a one-line doc (`option`); parsing
(`parse`) fills the defaults, converts and checks every value and names the dotted path of anything wrong:
an unknown key (`train.generatons: unknown key (did you mean generations?)`), a wrong type or a value out of
range. `override` applies `--set dotted.key=value` pairs (values are TOML literals). The NEAT settings of a
controller are a free sub-table handed to `jaxneat.NEATConfig.preset` (its own validation names the key,
prefixed here with the dotted path).

The top-level `experiment` key selects the experiment kind; `EXPERIMENTS` maps each kind to its schema and
the function that runs it ("module:function", imported on use). To add a kind: write its schema (a frozen
dataclass deriving from `ExperimentConfig`, with `option` fields) and its runner `run(folder, config,
progress)`, and add one line to `EXPERIMENTS`. `key_table(kind)` documents every key (docs/configuration.md).

Kind "reach": build the training sets, evolve the Position-Angle network and the Angle-Activation
network(s) with NEAT (a schedule of fitness stages each), evaluate closed-loop reaching on held-out targets
for every listed controller combination, draw the figures. Its defaults are the quick settings
(`experiments/configs/quick.toml`): an empty config runs the working design end to end in a few minutes.
"""

from __future__ import annotations

import dataclasses
import difflib
import importlib
import math
import re
import tomllib
import types
import typing
from typing import Any

from jaxarm.params import INTEGRATORS
from experiments import tasks
from experiments.features import (
    AA_INPUT_BLOCKS, BLOCK_SIZES, DERIVED_BLOCKS, PAPER_AA_INPUTS, TARGET_FRAMES, TARGET_TRANSFORMS,
)
from jaxneat.config import ConfigError as NEATConfigError
from jaxneat.config import NEATConfig


class ConfigError(ValueError):
    """A config key is unknown, has the wrong type or lies outside its allowed range (the message names it)."""


def option(default, doc: str, *, low=None, high=None, low_open=False, choices=None, length=None):
    """A config field: its default, one-line doc and checks (numbers within [low, high], `low_open` makes
    the lower bound exclusive; strings, or the items of a list, from `choices`; lists of `length` items)."""
    metadata = dict(doc=doc, low=low, high=high, low_open=low_open, choices=choices, length=length)
    if isinstance(default, (dict, list)) or dataclasses.is_dataclass(default):
        return dataclasses.field(default_factory=lambda: _copy(default), metadata=metadata)
    return dataclasses.field(default=default, metadata=metadata)


def _copy(value):
    if isinstance(value, dict):
        return {k: _copy(v) for k, v in value.items()}
    if isinstance(value, list):
        return tuple(_copy(v) for v in value)
    return value


# ---------------------------------------------------------------------------------------------------------
# Parsing: dict (from TOML or JSON) -> dataclass, with dotted-path errors
# ---------------------------------------------------------------------------------------------------------


def _join(path: str, key) -> str:
    return f"{path}.{key}" if path else str(key)


def _type_name(hint) -> str:
    if dataclasses.is_dataclass(hint):
        return "a table"
    origin = typing.get_origin(hint)
    if origin is tuple:
        item = typing.get_args(hint)[0]
        plural = {str: "strings", int: "integers", float: "numbers", bool: "booleans"}
        return "a list of tables" if dataclasses.is_dataclass(item) else f"a list of {plural[item]}"
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_type_name(a) for a in typing.get_args(hint) if a is not type(None))
    return {bool: "true or false", int: "an integer", float: "a number", str: "a string", dict: "a table"}[hint]


def _convert(value, hint, path: str):
    """`value` as type `hint`, or a ConfigError naming `path`."""
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        inner = [a for a in typing.get_args(hint) if a is not type(None)]
        return None if value is None else _convert(value, inner[0], path)
    wrong = ConfigError(f"{path}: expected {_type_name(hint)}, got {value!r}")
    if dataclasses.is_dataclass(hint):
        if not isinstance(value, dict):
            raise wrong
        return build(hint, value, path)
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise wrong
        item = typing.get_args(hint)[0]
        return tuple(_convert(v, item, _join(path, i)) for i, v in enumerate(value))
    if hint is dict:
        if not isinstance(value, dict):
            raise wrong
        return _copy(value)
    if hint is bool:
        if not isinstance(value, bool):
            raise wrong
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise wrong
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise wrong
        if not math.isfinite(value):
            raise ConfigError(f"{path}: must be finite, got {value!r}")
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise wrong
        return value
    raise AssertionError(f"{path}: no conversion for {hint}")


def _check_range(value, meta: dict, path: str) -> None:
    if value is None:
        return
    choices, length = meta.get("choices"), meta.get("length")
    if length is not None and len(value) != length:
        raise ConfigError(f"{path}: expected {length} values, got {len(value)}")
    for item, where in ([(value, path)] if not isinstance(value, tuple) else
                        [(v, _join(path, i)) for i, v in enumerate(value)]):
        if choices is not None and isinstance(item, str) and item not in choices:
            raise ConfigError(f"{where}: must be one of {', '.join(map(repr, choices))}, got {item!r}"
                              + _suggest(item, choices))
        if isinstance(item, (int, float)) and not isinstance(item, bool):
            low, high = meta.get("low"), meta.get("high")
            if low is not None and (item <= low if meta.get("low_open") else item < low):
                raise ConfigError(f"{where}: must be {'>' if meta.get('low_open') else '>='} {low}, got {item!r}")
            if high is not None and item > high:
                raise ConfigError(f"{where}: must be <= {high}, got {item!r}")


def _suggest(key: str, known) -> str:
    match = difflib.get_close_matches(key, list(known), n=1, cutoff=0.6)
    return f" (did you mean {match[0]}?)" if match else ""


def check_keys(data: dict, known, path: str) -> None:
    """A ConfigError for the first key of `data` not in `known`, with its dotted path and a suggestion."""
    for key in data:
        if key not in known:
            raise ConfigError(f"{_join(path, key)}: unknown key{_suggest(key, known)}")


def build(cls, data: dict, path: str = "", base=None):
    """An instance of the schema dataclass `cls` from `data`; keys it lacks come from `base` (default: the
    class defaults), so a partial table keeps the defaults of its parent's default instance."""
    if not isinstance(data, dict):
        raise ConfigError(f"{path or 'config'}: expected a table, got {data!r}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    check_keys(data, fields, path)
    base = cls() if base is None else base
    hints = typing.get_type_hints(cls)
    values = {}
    for name, field in fields.items():
        where = _join(path, name)
        if name not in data:
            values[name] = getattr(base, name)
            continue
        hint = hints[name]
        if dataclasses.is_dataclass(hint):
            if not isinstance(data[name], dict):
                raise ConfigError(f"{where}: expected a table, got {data[name]!r}")
            values[name] = build(hint, data[name], where, getattr(base, name))
        elif hint is dict:  # a free table (NEAT options): its keys override the default table's
            values[name] = {**getattr(base, name), **_convert(data[name], hint, where)}
        else:
            values[name] = _convert(data[name], hint, where)
        _check_range(values[name], field.metadata, where)
    instance = cls(**values)
    check = getattr(instance, "check", None)
    if check is not None:
        check(path)
    return instance


def to_dict(config) -> dict:
    """The plain nested dict of a config (JSON- and TOML-compatible except for unset optional keys, None)."""
    def plain(value):
        if dataclasses.is_dataclass(value):
            return {f.name: plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
        if isinstance(value, (tuple, list)):
            return [plain(v) for v in value]
        if isinstance(value, dict):
            return {k: plain(v) for k, v in value.items()}
        return value

    return plain(config)


def differences(a: dict, b: dict, path: str = "") -> list[str]:
    """Dotted paths where two config dicts differ."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for key in sorted(set(a) | set(b), key=str):
            out += differences(a.get(key), b.get(key), _join(path, key))
        return out
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        return [d for i, (x, y) in enumerate(zip(a, b)) for d in differences(x, y, _join(path, i))]
    return [] if a == b else [path]


# ---------------------------------------------------------------------------------------------------------
# Overrides: --set dotted.key=value
# ---------------------------------------------------------------------------------------------------------

_BARE_WORD = re.compile(r"[A-Za-z_][A-Za-z0-9_\-.+]*")


def parse_assignment(text: str) -> tuple[str, Any]:
    """("dotted.key", value) from "dotted.key=value"; the value is a TOML literal (a bare word that is not
    one, e.g. `reach`, is taken as a string)."""
    key, sep, literal = text.partition("=")
    key, literal = key.strip(), literal.strip()
    if not sep or not key or not literal:
        raise ConfigError(f"--set {text!r}: expected dotted.key=value")
    try:
        value = tomllib.loads(f"value = {literal}")["value"]
    except tomllib.TOMLDecodeError as error:
        if not _BARE_WORD.fullmatch(literal) or literal in ("true", "false", "inf", "nan"):
            raise ConfigError(f"--set {key}: {literal!r} is not a TOML value ({error})") from None
        value = literal
    return key, value


def override(data: dict, key: str, value) -> dict:
    """A copy of the config dict `data` with the dotted `key` set to `value` (list items by index)."""
    data = _unfreeze(data)
    parts = key.split(".")
    node = data
    for depth, part in enumerate(parts[:-1]):
        where = ".".join(parts[:depth + 1])
        if isinstance(node, list):
            if not part.isdigit() or int(part) >= len(node):
                raise ConfigError(f"--set {key}: {where} is not an item of the {len(node)}-item list")
            node = node[int(part)]
        elif isinstance(node, dict):
            if part not in node:
                raise ConfigError(f"--set {key}: {where}: unknown key{_suggest(part, node)}")
            node = node[part]
        else:
            raise ConfigError(f"--set {key}: {'.'.join(parts[:depth]) or key} is not a table")
    last = parts[-1]
    if isinstance(node, list):
        if not last.isdigit() or int(last) >= len(node):
            raise ConfigError(f"--set {key}: no item {last} in the {len(node)}-item list")
        node[int(last)] = value
    elif isinstance(node, dict):
        node[last] = value  # an unknown key is reported by `parse`, with a suggestion
    else:
        raise ConfigError(f"--set {key}: {'.'.join(parts[:-1])} is not a table")
    return data


def _unfreeze(value):
    if isinstance(value, dict):
        return {k: _unfreeze(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_unfreeze(v) for v in value]
    return value


# ---------------------------------------------------------------------------------------------------------
# Common sections
# ---------------------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class ArmConfig:
    integrator: str = option("semi_implicit_euler", "physics integrator (1 ms semi-implicit Euler or 2 ms RK4; "
                             "50 ms control step either way)", choices=INTEGRATORS)
    reference_fiber_length: float = option(0.9, "fibre length l_M / l_opt of every muscle at the reference "
                                           "posture (the arm's operating point)", low=0.5, high=1.5)


@dataclasses.dataclass(frozen=True)
class RunConfig:
    checkpoint_every: int = option(5, "save the NEAT state every this many generations (and at the end of "
                                   "every training stage)", low=1)


@dataclasses.dataclass(frozen=True)
class ExperimentConfig:
    """The keys every experiment kind has."""

    experiment: str = option("reach", "experiment kind: reach, table1 or claims")
    description: str = option("", "one-line description (shown by `list`)")
    seed: int = option(0, "seed of the NEAT runs (each controller adds its own offset; the datasets and "
                       "target sets have their own seeds); --seed sets it", low=0)
    arm: ArmConfig = option(ArmConfig(), "the arm model (jaxarm.default_params)")
    run: RunConfig = option(RunConfig(), "run orchestration")


# ---------------------------------------------------------------------------------------------------------
# Kind "reach"
# ---------------------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class PositionAngleSetConfig:
    """`experiments.datasets.position_angle_paper` (paper III.A)."""

    n_targets: int = option(31, "targets spread over the reach space (the paper's 31)", low=1)
    steps: int = option(200, "samples along the track to each target (the paper's 200)", low=1)
    max_step_deg: float = option(5.0, "largest joint rotation per step, deg", low=0.0, low_open=True)
    damping_m: float = option(0.02, "damping lambda of the damped least-squares label, m", low=0.0, low_open=True)
    noise_deg: float = option(1.0, "standard deviation of the noise added to each applied step, deg", low=0.0)
    range_fraction: float = option(0.7, "targets from the middle fraction of each joint's range", low=0.0,
                                   high=1.0, low_open=True)
    seed: int = option(0, "seed of the targets and the noise", low=0)


@dataclasses.dataclass(frozen=True)
class AngleActivationWorkingSetConfig:
    """`experiments.datasets.angle_activation_working` (classical PD + static-optimisation labels)."""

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
    """`experiments.datasets.angle_activation_paper` (paper III.B: the 3^9 excitation grid)."""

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
    """`experiments.datasets.closed_loop_reaches` (the reaches of a closed-loop fitness)."""

    n_long: int = option(6, "reaches from the reference posture to random targets", low=0)
    n_short: int = option(10, "short reaches from random postures (final approach and hold)", low=0)
    range_fraction: float = option(0.7, "postures from the middle fraction of each joint's range", low=0.0,
                                   high=1.0, low_open=True)
    short_rotation_deg: float = option(8.0, "short reaches: target posture within +-this of the start, deg",
                                       low=0.0)
    short_speed_rad_s: float = option(0.5, "short reaches: start speeds uniform in +-this, rad/s", low=0.0)
    seed: int = option(999, "seed (differs from the held-out targets')", low=0)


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
    steps: int = option(30, "closed_loop: control steps per reach", low=1)
    hold_steps: int = option(10, "closed_loop: the cost is the mean error over the last this many steps", low=1)
    tolerance_m: float = option(0.01, "closed_loop: error unit of the cost (and the held criterion), m", low=0.0,
                                low_open=True)
    cap_m: float = option(0.1, "closed_loop: errors are capped at this in the cost, m", low=0.0, low_open=True)
    epsilon_m: float = option(0.002, "closed_loop: MSAP stop radius, m", low=0.0)
    position_angle: str = option("neat", "closed_loop: the Position-Angle stage in the loop: the evolved "
                                 "network or the damped least-squares map", choices=("neat", "dls"))

    def check(self, path):
        if self.fitness != "regression" and self.near_target_boost:
            raise ConfigError(f"{_join(path, 'near_target_boost')}: only for regression stages, got "
                              f"{self.near_target_boost} with fitness {self.fitness!r}")
        if self.fitness == "closed_loop" and self.hold_steps > self.steps:
            raise ConfigError(f"{_join(path, 'hold_steps')}: must be <= steps ({self.steps}), got {self.hold_steps}")


def _neat_table(pop_size: int, overrides: dict) -> dict:
    """A controller's default `neat` table: the "paper" preset, a population size and overrides."""
    return {"preset": "paper", "pop_size": pop_size,
            **{k: list(v) if isinstance(v, tuple) else v for k, v in overrides.items()}}


_NEAT_KEYS = {f.name for f in dataclasses.fields(NEATConfig)} - {"num_inputs", "num_outputs"} | {"preset"}


def neat_config(table: dict, num_inputs: int, num_outputs: int, path: str) -> NEATConfig:
    """The `jaxneat.NEATConfig` of a controller's `neat` table (default preset "paper"), errors prefixed by
    its dotted `path`."""
    check_keys(table, _NEAT_KEYS, path)
    values = dict(table)
    try:
        return NEATConfig.preset(values.pop("preset", "paper"), num_inputs=num_inputs, num_outputs=num_outputs,
                                 **values)
    except NEATConfigError as error:
        raise ConfigError(f"{path}.{error}") from None


@dataclasses.dataclass(frozen=True)
class PositionAngleFeaturesConfig:
    """`experiments.features.PositionAngleFeatures`."""

    max_step_deg: float = option(5.0, "output scale: the largest joint rotation per step, deg", low=0.0,
                                 low_open=True)
    target_scale_m: float = option(0.05, "target input scale, m", low=0.0, low_open=True)
    target_transform: str = option("saturating", "target input: linear, or linear within target_scale_m and "
                                   "a unit direction beyond", choices=TARGET_TRANSFORMS)
    target_frames: tuple[str, ...] = option(["base"], "frames the target vector is given in (base = the "
                                            "paper's (x, y) relative to the hand)", choices=TARGET_FRAMES)

    def check(self, path):
        if not self.target_frames or len(set(self.target_frames)) != len(self.target_frames):
            raise ConfigError(f"{_join(path, 'target_frames')}: must be distinct names, got {list(self.target_frames)}")

    @property
    def num_inputs(self):
        return 3 + 2 * len(self.target_frames)


EXCITATION_SCALES = ("inertial", "calibrated", "unit")


@dataclasses.dataclass(frozen=True)
class AngleActivationFeaturesConfig:
    """`experiments.features.AngleActivationFeatures`."""

    inputs: tuple[str, ...] = option(list(tasks.AA_INPUTS), "input blocks, in order",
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
        where = _join(path, "inputs")
        if not self.inputs or len(set(self.inputs)) != len(self.inputs):
            raise ConfigError(f"{where}: must be distinct block names, got {list(self.inputs)}")
        if "dtheta" not in self.inputs and "fiber_length_change" not in self.inputs:
            raise ConfigError(f"{where}: must include dtheta or fiber_length_change (the commanded rotation)")

    @property
    def num_inputs(self):
        return sum(BLOCK_SIZES[b] for b in self.inputs)


class _Controller:
    """What both controller tables check: the NEAT table and a non-empty schedule (`check_stage` per stage)."""

    def check(self, path):
        refine_every = self.neat_config(path).refine_every
        if refine_every:
            raise ConfigError(f"{_join(path, 'neat')}.refine_every: gradient refinement is not part of reach runs "
                              f"(the claims experiment measures it), got {refine_every}")
        if not self.stages:
            raise ConfigError(f"{_join(path, 'stages')}: needs at least one stage")
        for i, stage in enumerate(self.stages):
            self.check_stage(f"{_join(path, 'stages')}.{i}", stage)
            if self.recurrent and stage.fitness != "closed_loop":
                raise ConfigError(f"{_join(path, 'stages')}.{i}.fitness: a recurrent network (recurrent = true) "
                                  f"trains on closed-loop reaches only (its memory needs time steps), got "
                                  f"{stage.fitness!r}")

    def neat_config(self, path):
        where = _join(path, "neat")
        if "feed_forward" in self.neat:
            raise ConfigError(f"{where}.feed_forward: set by the Angle-Activation controllers' recurrent option, "
                              "not in the neat table")
        return neat_config({**self.neat, "feed_forward": not self.recurrent}, self.features.num_inputs,
                           self.num_outputs, where)


@dataclasses.dataclass(frozen=True)
class PositionAngleControllerConfig(_Controller):
    enabled: bool = option(True, "the controller can be used: trained if an evaluated combination needs it")
    features: PositionAngleFeaturesConfig = option(
        PositionAngleFeaturesConfig(target_frames=tasks.PA_TARGET_FRAMES), "input/output scaling")
    neat: dict = option(_neat_table(150, tasks.PA_NEAT_OVERRIDES), "jaxneat.NEATConfig options (any key of the "
                        "jaxneat section): the keys given override these, which override the preset (paper or "
                        "neat-python); inputs and outputs come from the features")
    stages: tuple[StageConfig, ...] = option([StageConfig("regression", 100, near_target_boost=4.0)],
                                             "the training schedule")

    num_outputs = 3
    recurrent = False  # feed-forward only: it trains on its dataset

    @staticmethod
    def check_stage(where, stage):
        if stage.fitness != "regression":
            raise ConfigError(f"{where}.fitness: the Position-Angle network trains on its dataset only "
                              f"('regression'), got {stage.fitness!r}")


@dataclasses.dataclass(frozen=True)
class AngleActivationControllerConfig(_Controller):
    enabled: bool = option(True, "the controller can be used: trained if an evaluated combination needs it")
    features: AngleActivationFeaturesConfig = option(
        AngleActivationFeaturesConfig(inputs=tasks.AA_INPUTS), "input/output scaling")
    neat: dict = option(_neat_table(100, tasks.AA_NEAT_OVERRIDES), "jaxneat.NEATConfig options (as for "
                        "position_angle)")
    stages: tuple[StageConfig, ...] = option([StageConfig("closed_loop", 40, position_angle="dls")],
                                             "the training schedule")
    recurrent: bool = option(False, "a recurrent network with memory (NEAT feed_forward = false: cycles and "
                             "self-loops; its node values carry over from one control step to the next, zero at "
                             "the start of every reach); closed-loop stages only")

    num_outputs = 9

    @staticmethod
    def check_stage(where, stage):
        if stage.near_target_boost:
            raise ConfigError(f"{where}.near_target_boost: only for Position-Angle nets (their samples have a "
                              f"target), got {stage.near_target_boost}")


# The paper-faithful pair: the paper's inputs, the NEAT paper's settings, regression on the paper's sets.
_PAPER_PA = PositionAngleControllerConfig(
    enabled=False, features=PositionAngleFeaturesConfig(),
    neat={"preset": "paper", "output_activation": "tanh"}, stages=(StageConfig("regression", 150),))
_PAPER_AA = AngleActivationControllerConfig(
    enabled=False, features=AngleActivationFeaturesConfig(inputs=PAPER_AA_INPUTS, excitation_scale="calibrated"),
    neat={"preset": "paper"}, stages=(StageConfig("regression", 150),))


@dataclasses.dataclass(frozen=True)
class ReachControllersConfig:
    position_angle: PositionAngleControllerConfig = option(
        PositionAngleControllerConfig(), "Position-Angle network (theta + target -> dtheta, Fig. 6), working "
        "design: the target seen from the three links")
    angle_activation_working: AngleActivationControllerConfig = option(
        AngleActivationControllerConfig(), "Angle-Activation network, working design: commanded fibre-length "
        "change and fibre velocities, evolved on closed-loop reaching")
    position_angle_paper: PositionAngleControllerConfig = option(
        _PAPER_PA, "Position-Angle network, the paper's design: theta and the target relative to the hand")
    angle_activation_paper: AngleActivationControllerConfig = option(
        _PAPER_AA, "Angle-Activation network, the paper's design: l_CE, v_CE, dtheta (21 inputs) on the grid set "
        "(Fig. 7)")


# Combination parts: the controller each one needs (None: an analytic stage, always there).
PA_SOURCES = {"dls": None, "neat_pa": "position_angle", "neat_pa_paper": "position_angle_paper"}
AA_SOURCES = {"classical": None, "neat_aa_working": "angle_activation_working",
              "neat_aa_paper": "angle_activation_paper"}
SOURCE_CONTROLLERS = {**PA_SOURCES, **AA_SOURCES}
# Training order (the closed-loop stages may use the evolved Position-Angle network) and NEAT seed offsets.
CONTROLLERS = {"position_angle": 0, "angle_activation_working": 1, "position_angle_paper": 3,
               "angle_activation_paper": 2}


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
    seed: int = option(12345, "seed of the held-out targets", low=0)
    min_distance_m: float = option(0.01, "least distance of a held-out target from every training target, m",
                                   low=0.0)
    range_fraction: float = option(0.7, "held-out targets from the middle fraction of each joint's range",
                                   low=0.0, high=1.0, low_open=True)
    n_starts: int = option(1, "start postures, at rest: the reference posture (the run's initial posture) "
                           "first, then random ones", low=1)
    starts_seed: int = option(777, "seed of the random start postures", low=0)
    steps: int = option(60, "control steps (50 ms) per reach", low=1)
    epsilon_m: float = option(0.002, "MSAP stop radius, m", low=0.0)
    hold_steps: int = option(10, "success = held: error below tolerance_m after each of the last this many steps",
                             low=1)
    tolerance_m: float = option(0.01, "success tolerance, m", low=0.0, low_open=True)
    combinations: tuple[str, ...] = option(
        ["reference", "neat_pa+classical", "neat_pa+neat_aa_working", "dls+neat_aa_working"],
        "controller combinations: reference (DLS + classical) or PA+AA, PA in {dls, neat_pa, neat_pa_paper}, AA "
        "in {classical, neat_aa_working, neat_aa_paper}")

    def check(self, path):
        if self.hold_steps > self.steps:
            raise ConfigError(f"{_join(path, 'hold_steps')}: must be <= steps ({self.steps}), got {self.hold_steps}")
        if not self.combinations or len(set(self.combinations)) != len(self.combinations):
            raise ConfigError(f"{_join(path, 'combinations')}: must be distinct names, got {list(self.combinations)}")
        for i, name in enumerate(self.combinations):
            try:
                combination_parts(name)
            except ConfigError as error:
                raise ConfigError(f"{_join(path, 'combinations')}.{i}: {error}") from None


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
# Registry and entry points
# ---------------------------------------------------------------------------------------------------------

# kind -> (schema "module:Class", runner "module:function"), imported on use
EXPERIMENTS = {
    "reach": ("experiments.config:ReachConfig", "experiments.seeds:run_reach"),
    "claims": ("experiments.claims:ClaimsConfig", "experiments.claims:run_claims"),
    "table1": ("experiments.table1:Table1Config", "experiments.table1:run_table1"),
}


def _load(reference: str):
    module, _, name = reference.partition(":")
    return getattr(importlib.import_module(module), name)


def schema(kind: str):
    if kind not in EXPERIMENTS:
        raise ConfigError(f"experiment: unknown kind {kind!r}; known: {', '.join(EXPERIMENTS)}"
                          + _suggest(kind, EXPERIMENTS))
    return _load(EXPERIMENTS[kind][0])


def runner(kind: str):
    schema(kind)
    return _load(EXPERIMENTS[kind][1])


def parse(data: dict):
    """The validated config of a dict (a TOML file's tables, or a saved config.json)."""
    if not isinstance(data, dict):
        raise ConfigError(f"config: expected a table, got {data!r}")
    kind = data.get("experiment", ExperimentConfig.experiment)
    if not isinstance(kind, str):
        raise ConfigError(f"experiment: expected a string, got {kind!r}")
    return build(schema(kind), data)


def parse_text(text: str, source: str = "config"):
    """The validated config of TOML text (`source` names it in a syntax error)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise ConfigError(f"{source}: not valid TOML: {error}") from None
    return parse(data)


def resolve(text: str, source: str = "config", seed: int | None = None, assignments=()):
    """The config as run: the TOML text parsed, then `seed` (if given) and the `--set` assignments applied
    (each "dotted.key=value"); every step validated."""
    config = parse_text(text, source)
    data = to_dict(config)
    if seed is not None:
        data = override(data, "seed", seed)
    for assignment in assignments:
        data = override(data, *parse_assignment(assignment))
    return parse(data)


# ---------------------------------------------------------------------------------------------------------
# Documentation
# ---------------------------------------------------------------------------------------------------------


def toml_literal(value) -> str:
    """`value` written as a TOML literal (None: "unset")."""
    if value is None:
        return "unset"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, float):
        return repr(value) if value != int(value) or abs(value) >= 1e16 else f"{value:.1f}"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(toml_literal(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {toml_literal(v)}" for k, v in value.items()) + "}"
    if dataclasses.is_dataclass(value):
        base, fields = type(value)(), dataclasses.fields(value)  # the first key, and those off their defaults
        return toml_literal({f.name: getattr(value, f.name) for i, f in enumerate(fields)
                             if i == 0 or getattr(value, f.name) != getattr(base, f.name)})
    raise TypeError(f"no TOML form for {value!r}")


def key_rows(cls, instance=None, prefix: str = "", seen=None) -> list[tuple[str, str, str]]:
    """(dotted key, default as TOML, doc) of every key of schema `cls` (defaults of `instance`). The keys of
    the tables in a list of tables (e.g. the stages of every controller) are given once per table schema,
    under `parent.*.name[].key`."""
    instance = cls() if instance is None else instance
    seen = set() if seen is None else seen
    hints = typing.get_type_hints(cls)
    rows = []
    for field in dataclasses.fields(cls):
        key, hint, value = _join(prefix, field.name), hints[field.name], getattr(instance, field.name)
        if dataclasses.is_dataclass(hint):
            rows += key_rows(hint, value, key, seen)
            continue
        rows.append((key, toml_literal(value), field.metadata["doc"]))
        item = typing.get_args(hint)[0] if typing.get_origin(hint) is tuple else None
        if dataclasses.is_dataclass(item) and item not in seen:
            seen.add(item)
            parts = key.split(".")
            general = ".".join(parts[:-2] + ["*"] * (len(parts) > 1) + parts[-1:]) + "[]"
            rows += key_rows(item, prefix=general, seen=seen)
    return rows


def key_table(kind: str = "reach") -> str:
    """The Markdown table of every key of experiment `kind` with its default and doc (docs/configuration.md)."""
    lines = ["| key | default | meaning |", "|---|---|---|"]
    for key, default, doc in key_rows(schema(kind)):
        lines.append(f"| `{key}` | `{default.replace('|', '&#124;')}` | {doc.replace('|', '&#124;')} |")
    return "\n".join(lines) + "\n"

"""The config schema engine: TOML tables parsed into frozen, validated dataclasses.

A config is a TOML file of nested tables. Every key has a default and a one-line doc (`option`); parsing
(`build`) fills the defaults, converts and checks every value and names the dotted path of anything wrong:
an unknown key (`train.generatons: unknown key (did you mean generations?)`), a wrong type or a value out of
range. `override` applies `--set dotted.key=value` pairs (values are TOML literals). The NEAT settings of a
controller are a free sub-table handed to `jaxneat.NEATConfig.preset` (`neat_config`; its own validation
names the key, prefixed here with the dotted path). `key_rows` documents every key of a schema.

Nothing here knows an experiment kind: the kinds' schemas derive from `ExperimentConfig` (in the kind
modules, `experiments.reach_experiment`, `experiments.table1`, `experiments.claims`), and
`experiments.config` maps each kind name to its schema and runner.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import re
import tomllib
import types
import typing
from typing import Any

from jaxarm.params import INTEGRATORS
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


def join(path: str, key) -> str:
    """The dotted path of `key` below `path` ("" at the top)."""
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
        return tuple(_convert(v, item, join(path, i)) for i, v in enumerate(value))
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
                        [(v, join(path, i)) for i, v in enumerate(value)]):
        if choices is not None and isinstance(item, str) and item not in choices:
            raise ConfigError(f"{where}: must be one of {', '.join(map(repr, choices))}, got {item!r}"
                              + suggest(item, choices))
        if isinstance(item, (int, float)) and not isinstance(item, bool):
            low, high = meta.get("low"), meta.get("high")
            if low is not None and (item <= low if meta.get("low_open") else item < low):
                raise ConfigError(f"{where}: must be {'>' if meta.get('low_open') else '>='} {low}, got {item!r}")
            if high is not None and item > high:
                raise ConfigError(f"{where}: must be <= {high}, got {item!r}")


def suggest(key: str, known) -> str:
    """" (did you mean X?)" for the closest of `known` to a mistyped `key`, or ""."""
    match = difflib.get_close_matches(key, list(known), n=1, cutoff=0.6)
    return f" (did you mean {match[0]}?)" if match else ""


def check_keys(data: dict, known, path: str) -> None:
    """A ConfigError for the first key of `data` not in `known`, with its dotted path and a suggestion."""
    for key in data:
        if key not in known:
            raise ConfigError(f"{join(path, key)}: unknown key{suggest(key, known)}")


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
        where = join(path, name)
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
            out += differences(a.get(key), b.get(key), join(path, key))
        return out
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        return [d for i, (x, y) in enumerate(zip(a, b)) for d in differences(x, y, join(path, i))]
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
                raise ConfigError(f"--set {key}: {where}: unknown key{suggest(part, node)}")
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
# A controller's NEAT table
# ---------------------------------------------------------------------------------------------------------


def neat_table(pop_size: int, overrides: dict) -> dict:
    """A controller's default `neat` table: the "paper" preset, a population size and overrides."""
    return {"preset": "paper", "pop_size": pop_size,
            **{k: list(v) if isinstance(v, tuple) else v for k, v in overrides.items()}}


NEAT_KEYS = {f.name for f in dataclasses.fields(NEATConfig)} - {"num_inputs", "num_outputs"} | {"preset"}


def neat_config(table: dict, num_inputs: int, num_outputs: int, path: str) -> NEATConfig:
    """The `jaxneat.NEATConfig` of a controller's `neat` table (default preset "paper"), errors prefixed by
    its dotted `path`."""
    check_keys(table, NEAT_KEYS, path)
    values = dict(table)
    try:
        return NEATConfig.preset(values.pop("preset", "paper"), num_inputs=num_inputs, num_outputs=num_outputs,
                                 **values)
    except NEATConfigError as error:
        raise ConfigError(f"{path}.{error}") from None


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
        key, hint, value = join(prefix, field.name), hints[field.name], getattr(instance, field.name)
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


def key_table(cls) -> str:
    """The Markdown table of every key of schema `cls` with its default and doc (docs/configuration.md)."""
    lines = ["| key | default | meaning |", "|---|---|---|"]
    for key, default, doc in key_rows(cls):
        lines.append(f"| `{key}` | `{default.replace('|', '&#124;')}` | {doc.replace('|', '&#124;')} |")
    return "\n".join(lines) + "\n"

"""Experiment configs: the experiment kinds, and a config file (TOML) parsed into the validated config of its
kind.

The top-level `experiment` key selects the kind; `EXPERIMENTS` maps each kind name to its schema (a frozen
dataclass deriving from `schema.ExperimentConfig`, with `schema.option` fields) and the function that runs
it, `run(folder, config, budget)` (`experiments.runner.run` calls it on a prepared run folder). Each kind is
one module holding both: `experiments.reach_experiment` (its seeds axis in `experiments.seeds`),
`experiments.table1`, `experiments.claims`. To add a kind: write that module and add one line here.
`key_table(kind)` documents every key of a kind (docs/configuration.md); the engine that parses and checks
the tables is `experiments.schema`.
"""

from __future__ import annotations

import tomllib

from experiments import claims, reach_experiment, seeds, table1
from experiments.schema import (
    ConfigError, ExperimentConfig, build, key_table as schema_key_table, override, parse_assignment, suggest, to_dict,
)

# kind -> (schema, runner)
EXPERIMENTS = {
    "reach": (reach_experiment.ReachConfig, seeds.run_reach),
    "claims": (claims.ClaimsConfig, claims.run_claims),
    "table1": (table1.Table1Config, table1.run_table1),
}


def schema_of(kind: str):
    """The schema (dataclass) of experiment `kind`."""
    if kind not in EXPERIMENTS:
        raise ConfigError(f"experiment: unknown kind {kind!r}; known: {', '.join(EXPERIMENTS)}"
                          + suggest(kind, EXPERIMENTS))
    return EXPERIMENTS[kind][0]


def runner_of(kind: str):
    """The function that runs experiment `kind` on a prepared run folder."""
    schema_of(kind)
    return EXPERIMENTS[kind][1]


def parse(data: dict):
    """The validated config of a dict (a TOML file's tables, or a saved config.json)."""
    if not isinstance(data, dict):
        raise ConfigError(f"config: expected a table, got {data!r}")
    kind = data.get("experiment", ExperimentConfig.experiment)
    if not isinstance(kind, str):
        raise ConfigError(f"experiment: expected a string, got {kind!r}")
    return build(schema_of(kind), data)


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


def key_table(kind: str = "reach") -> str:
    """The Markdown table of every key of experiment `kind` with its default and doc (docs/configuration.md)."""
    return schema_key_table(schema_of(kind))

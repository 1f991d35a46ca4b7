"""Run folders: one experiment writes one folder, stage by stage, and resumes where it stopped.

A run is a list of named stages (build a dataset, one NEAT training stage of a controller, the evaluation,
the figures). Each stage writes its files atomically and is then marked done in `metrics.json`, with its
wall time; `--resume` skips the stages that are done and continues a half-finished NEAT stage from its last
checkpoint. Later stages always read what earlier ones wrote from the folder (datasets, genomes, feature
scalings, NEAT states), so a resumed run computes from exactly the same inputs as an uninterrupted one and
ends with the same genomes and metrics, bit for bit (only wall times differ).

Every run folder holds config.toml (the config file as given), config.json (the config as run: defaults
filled, --seed / --set applied), metrics.json (progress and results) and log.txt (every progress line); each
kind adds its own files (docs/run_folder.md). `prepare` creates one (or checks one to resume), `RunFolder`
runs stages in it, `summary` describes one for `show`.
"""

from __future__ import annotations

import json
import math
import pathlib
import tempfile
import time
from collections.abc import Callable

import numpy as np

from experiments.reach_metrics import reach_table
from experiments.schema import ConfigError, build, differences, to_dict
from experiments.shares import Share
from jaxneat.genome_io import write_atomically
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


def json_safe(value):
    """`value` with NaN / inf replaced by None (metrics.json is strict JSON)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, np.generic):
        return json_safe(value.item())
    return value


def write_json(path, value) -> None:
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomically(path, (json.dumps(json_safe(value), indent=1, allow_nan=False) + "\n").encode())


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
    """The files of one run: paths, metrics.json (progress and results) and the progress log; `share`: this
    process's place among the processes the run is divided among (`experiments.shares`; one process by
    default)."""

    def __init__(self, path, echo: Callable[[str], None] = print, share: Share = Share()):
        self.path = pathlib.Path(path)
        self.echo = echo
        self.share = share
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


def read_config(folder) -> dict:
    """The config dict a run folder was run with (its config.json; a RunError for a folder that is not a run)."""
    path = pathlib.Path(folder) / CONFIG_AS_RUN
    if not path.exists():
        raise RunError(f"{folder}: no {CONFIG_AS_RUN} (not a run folder)")
    return read_json(path)


def recorded_overrides(folder) -> list[str]:
    """The --seed / --set assignments ("dotted.key=value") a run folder was started with."""
    if not (pathlib.Path(folder) / METRICS).exists():
        raise RunError(f"--resume: {folder} holds no run (no {METRICS})")
    overrides = load_metrics(folder).get("overrides")
    if not isinstance(overrides, list) or not all(isinstance(o, str) for o in overrides):
        raise RunError(f"{pathlib.Path(folder) / METRICS}: overrides: expected a list of strings, got {overrides!r}")
    return overrides


def check_same_config(folder, config, who: str) -> None:
    """A RunError unless ``config`` is the one ``folder`` was run with (naming the differing keys). Keys added
    to the schema after the run was started count at their defaults (which keep the former behaviour)."""
    recorded = read_json(pathlib.Path(folder) / CONFIG_AS_RUN)
    try:
        recorded = to_dict(build(type(config), recorded))
    except ConfigError:  # a key the schema no longer has: compare as saved, which names it
        pass
    changed = differences(json.loads(json.dumps(recorded)), json.loads(json.dumps(to_dict(config))))
    if changed:
        raise RunError(f"{who}: the config differs from the one {folder} was run with, at: "
                       f"{', '.join(changed[:8])}{' ...' if len(changed) > 8 else ''}")


def prepare(folder, config, *, config_name: str, source: str, source_text: str, assignments=(),
            resume: bool = False) -> pathlib.Path:
    """Create a new run folder (config.toml, config.json, metrics.json, which records `assignments`, the
    --seed / --set overrides), or check that `folder` holds a run of the same config to resume. Returns its
    path."""
    folder = pathlib.Path(folder)
    as_run = to_dict(config)
    if resume:
        if not (folder / CONFIG_AS_RUN).exists() or not (folder / METRICS).exists():
            raise RunError(f"--resume: {folder} holds no run (no {CONFIG_AS_RUN} / {METRICS})")
        check_same_config(folder, config, "--resume")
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


class Budget:
    """Counts generations for `stop_after_generations`."""

    def __init__(self, limit):
        self.limit, self.count = limit, 0

    def tick(self):
        self.count += 1
        if self.limit is not None and self.count >= self.limit:
            raise Interrupted(f"stopped after {self.count} generations (stop_after_generations)")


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
                     f"of population {c['pop_size']}, {counted(c['hidden_nodes'], 'hidden node')}, "
                     f"{counted(c['enabled_connections'], 'enabled connection')}, {c['train_wall_s']:.1f} s (evaluation "
                     f"{c['eval_s']:.1f} s, reproduction {c['reproduction_s']:.1f} s)")
        if r := c.get("refine"):
            lines.append(f"  then {r['steps']} gradient steps: fitness {r['fitness_before']:.4f} -> {r['fitness_after']:.4f} "
                         f"on {r['reaches']} other reaches, {r['wall_s']:.1f} s: the "
                         f"{'refined' if r['accepted'] else 'evolved'} net is the controller")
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

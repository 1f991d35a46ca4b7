"""Running an experiment: a prepared run folder (`experiments.runfolder.prepare`) run, or continued, by the
runner of its kind (`experiments.config.EXPERIMENTS`), and the config a run folder was run with."""

from __future__ import annotations

import shlex
import time
from collections.abc import Callable

from experiments import config as experiment_config
from experiments.runfolder import LOG, METRICS, Budget, RunFolder, Stopped, read_config
from experiments.shares import Share


def config_as_run(folder) -> object:
    """The validated config a run folder was run with (``RunError`` for a folder that is not a run)."""
    return experiment_config.parse(read_config(folder))


def run(folder, *, echo: Callable[[str], None] = print, stop_after_generations: int | None = None,
        share: Share = Share()) -> dict:
    """Run (or continue) the experiment of a prepared folder; returns its metrics.

    stop_after_generations: raise `Interrupted` once this many NEAT generations have run in this call (right
    after that generation, as a kill would; for testing resumption). share: process 0's place when the run is
    divided among processes (a kind that divides its runs reads it from the `RunFolder`).
    """
    rf = RunFolder(folder, echo, share)
    config = config_as_run(folder)
    rf.say(f"run {rf.metrics['config_name']} ({config.experiment}) in {rf.path}")
    budget = Budget(stop_after_generations)
    start = time.perf_counter()
    try:
        experiment_config.runner_of(config.experiment)(rf, config, budget)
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

"""Command line of the project: `python -m experiments SUBCOMMAND ...`.

Each subcommand is one `add_<name>(subparsers)` function that defines its arguments and sets `run` to the
function executing it; `main` dispatches, and prints a user error (a bad config, folder or CSV) as one line
with exit status 2. Subcommands: run, list, reach, show, config-doc, arm-demo.
"""

import argparse
import dataclasses
import math
import pathlib
import shlex
import sys

import jax
import jax.numpy as jnp
import numpy as np

import jaxarm
from experiments import compile_cache, cpu_devices, runfolder, runner, seeds, table1
from experiments import config as experiment_config
from experiments.reach_experiment import AA_SOURCES, PA_SOURCES
from experiments.runfolder import RunError
from experiments.schema import ConfigError
from experiments.shares import Share, SharesIncomplete, check_coordinator, detected_share
from jaxarm import plot

CONFIGS = pathlib.Path(__file__).resolve().parent / "configs"
RUNS = pathlib.Path("runs")
INTERRUPTED = 130  # the exit status of a command stopped by Ctrl-C (128 + SIGINT), as shells report it


class UsageError(ValueError):
    """A bad command-line argument or input file (the message names it)."""


def shipped_configs() -> list[pathlib.Path]:
    return sorted(CONFIGS.glob("*.toml"))


def find_config(name_or_path: str) -> tuple[pathlib.Path, str]:
    """(path, config name) of a config file path or the name of a shipped config."""
    path = pathlib.Path(name_or_path)
    if path.is_file():
        return path, path.stem
    shipped = CONFIGS / f"{name_or_path}.toml"
    if shipped.is_file():
        return shipped, name_or_path
    names = ", ".join(p.stem for p in shipped_configs())
    raise UsageError(f"{name_or_path}: no such config file, and no shipped config of that name (shipped: {names})")


def default_folder(name: str, seed: int, resume: bool) -> pathlib.Path:
    """runs/NAME-seedN; a new run takes the first of runs/NAME-seedN, -2, -3, ... not yet used, --resume the
    last one used."""
    candidates = (RUNS / f"{name}-seed{seed}{'' if k == 1 else f'-{k}'}" for k in range(1, 10_000))
    used = lambda folder: folder.exists() and any(folder.iterdir())
    if not resume:
        return next(folder for folder in candidates if not used(folder))
    last = None
    for folder in candidates:
        if not used(folder):
            break
        last = folder
    if last is None:
        raise UsageError(f"--resume: no run folder {RUNS / f'{name}-seed{seed}'} (pass --out DIR)")
    return last


def process_share(args) -> Share:
    """This process's place among the processes a run is divided among (one process without the flags)."""
    explicit = (args.num_processes, args.process_id)
    if args.distributed and (args.coordinator or any(v is not None for v in explicit)):
        raise UsageError("--distributed: detects the cluster itself; give it without --coordinator, "
                         "--num-processes and --process-id")
    if args.wait is not None and not args.wait > 0:
        raise UsageError(f"--wait: expected a positive number of seconds, got {args.wait:g}")
    wait = {} if args.wait is None else {"wait_s": args.wait}
    try:
        if args.coordinator:
            check_coordinator(args.coordinator)
        if args.distributed:
            return dataclasses.replace(detected_share(), **wait)
        if (explicit[0] is None) != (explicit[1] is None):
            raise UsageError("--num-processes and --process-id: give both (or neither)")
        if args.coordinator and explicit[0] is None:
            raise UsageError("--coordinator: give --num-processes and --process-id with it")
        return Share(args.process_id, args.num_processes, **wait) if explicit[0] is not None else Share(**wait)
    except ValueError as error:
        raise UsageError(str(error)) from None


def run(args):
    """Run an experiment (datasets, NEAT training, evaluation, figures) into one folder."""
    share = process_share(args)
    if share.count > 1 and not args.out:
        raise UsageError("--out: a run divided among processes needs the same --out DIR in every process")
    path, name = find_config(args.config)
    text = path.read_text()
    assignments = ([f"seed={args.seed}"] if args.seed is not None else []) + list(args.set)
    config = experiment_config.resolve(text, str(path), assignments=assignments)
    folder = pathlib.Path(args.out) if args.out else default_folder(name, config.seed, args.resume)
    if args.resume:  # the run's own --seed / --set first; those given now may repeat or change them
        recorded = runfolder.recorded_overrides(folder)
        try:
            config = experiment_config.resolve(text, str(path), assignments=recorded + assignments)
        except ConfigError as error:
            raise UsageError(f"--resume: the overrides {folder} was run with ({' '.join(recorded)}) do not apply "
                             f"to {path}: {error}") from None
    run_share = {"table1": table1.run_share, "reach": seeds.run_share}.get(config.experiment)
    if config.experiment == "reach" and not config.seeds:
        run_share = None  # one seed: nothing to divide
    if share.count > 1 and run_share is None:
        raise UsageError(f"--num-processes: only table1 and a reach config with several `seeds` divide their runs "
                         f"among processes, not this {config.experiment!r} config")
    processes = [] if share.count == 1 else ["--num-processes", str(share.count), "--process-id", str(share.index)]
    try:
        if share.index > 0:  # process 0 owns the run folder; the others add their shares to it
            run_share(folder, config, share, args.resume)
        else:
            runfolder.prepare(folder, config, config_name=name, source=str(path), source_text=text,
                              assignments=assignments, resume=args.resume)
            runner.run(folder, share=share)
    except runfolder.Stopped as stop:
        command = shlex.join(["python", "-m", "experiments", "run", args.config, "--out", str(folder), *processes,
                              "--resume"])
        print(f"python -m experiments run: stopped {stop}; to continue: {command}", file=sys.stderr)
        return INTERRUPTED
    return 0


def add_run(subparsers):
    parser = subparsers.add_parser("run", help="run an experiment config into a run folder", description=run.__doc__)
    parser.add_argument("config", metavar="CONFIG", help="a config file (TOML) or the name of a shipped config "
                        "(see `list`)")
    parser.add_argument("--out", metavar="DIR", help="run folder (default: runs/CONFIG-seedN)")
    parser.add_argument("--seed", type=int, help="the NEAT seed (the config's `seed` key)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a config key, e.g. --set controllers.position_angle.stages.0.generations=5 "
                             "(value: a TOML literal); repeatable")
    parser.add_argument("--resume", action="store_true", help="continue the run in --out (default: the last "
                        "runs/CONFIG-seedN) where it stopped, with the --seed / --set it was started with")
    group = parser.add_argument_group("a run divided among processes (table1, reach with several seeds; "
                                      "docs/distributed.md)")
    group.add_argument("--num-processes", type=int, metavar="N", help="processes the runs are divided among")
    group.add_argument("--process-id", type=int, metavar="I", help="this process (0 .. N-1): runs I, I+N, ...; "
                       "process 0 merges the shares")
    group.add_argument("--coordinator", metavar="HOST:PORT", help="process 0's address as jax.distributed "
                       "takes it (optional: a divided sweep shares only the run folder)")
    group.add_argument("--distributed", action="store_true", help="N and I from the cluster JAX detects "
                       "(SLURM, Open MPI, ...)")
    group.add_argument("--wait", type=float, metavar="SECONDS", help="how long a process waits for the others' "
                       "files (default 3600)")
    parser.set_defaults(run=run)


def list_configs(args):
    """The shipped configs, one line each: name, experiment kind, description."""
    for path in shipped_configs():
        try:
            config = experiment_config.parse_text(path.read_text(), str(path))
            print(f"{path.stem:12s} {config.experiment:8s} {config.description}")
        except ConfigError as error:
            print(f"{path.stem:12s} invalid: {error}")
    return 0


def add_list(subparsers):
    parser = subparsers.add_parser("list", help="list the shipped configs", description=list_configs.__doc__)
    parser.set_defaults(run=list_configs)


def read_targets(path) -> list[tuple[float, float]]:
    """Targets (x, y) in m from a CSV file with the header `x,y`, one target per row (UTF-8, with or without
    the byte-order mark that spreadsheet programs write)."""
    path = pathlib.Path(path)
    try:
        lines = path.read_text(encoding="utf-8-sig").splitlines()
    except OSError as error:
        raise UsageError(f"--targets {path}: {error.strerror}") from None
    except UnicodeDecodeError as error:
        raise UsageError(f"--targets {path}: not UTF-8 text ({error.reason} at byte {error.start})") from None
    if not lines or [c.strip().lower() for c in lines[0].split(",")] != ["x", "y"]:
        raise UsageError(f"{path} line 1: expected the header x,y, got {lines[0] if lines else ''!r}")
    targets = []
    for number, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        cells = line.split(",")
        try:
            x, y = (float(c) for c in cells)
        except ValueError:
            raise UsageError(f"{path} line {number}: expected two numbers x,y in m, got {line!r}") from None
        if not (math.isfinite(x) and math.isfinite(y)):
            raise UsageError(f"{path} line {number}: the target must be finite, got {line!r}")
        targets.append((x, y))
    if not targets:
        raise UsageError(f"{path}: no targets after the header")
    return targets


def reach(args):
    """Run the trained control model of a run from its initial posture on the targets of a CSV file (header
    x,y; metres, in the frame of jaxarm.endpoint) and write the per-target results and their summary as JSON."""
    targets = read_targets(args.targets)
    out = pathlib.Path(args.out) if args.out else pathlib.Path(args.targets).with_suffix(".reach.json")
    runfolder.check_writable(out, "--out" if args.out else "output (next to --targets; pass --out)")
    result = seeds.reach_targets(args.run_dir, targets, args.steps, args.controller)
    runfolder.write_json(out, result)
    s = result["summary"]
    if s["n_unreachable"]:
        away = ", ".join(f"({r['x']:g}, {r['y']:g})" for r in result["targets"] if not r["reachable"])
        print(f"python -m experiments reach: warning: {s['n_unreachable']} of {len(targets)} targets are out of the "
              f"arm's reach (no posture inside the joint limits puts the hand within "
              f"{1e3 * result['reachable_tolerance_m']:g} mm), left out of the summary: {away} m", file=sys.stderr)
    print(f"{args.controller}: held {100 * s['success_rate']:.1f} % of {s['n']} reachable targets, median "
          f"{1e3 * s['median_error_m']:.2f} mm, mean {1e3 * s['mean_error_m']:.2f} mm, p95 {1e3 * s['p95_error_m']:.2f} mm")
    print(out)
    return 0


def add_reach(subparsers):
    parser = subparsers.add_parser("reach", help="run a trained control model on targets from a CSV file",
                                   description=reach.__doc__)
    parser.add_argument("run_dir", metavar="RUN_DIR", help="a run folder")
    parser.add_argument("--targets", required=True, metavar="FILE.csv", help="targets, header x,y, in m")
    parser.add_argument("--out", metavar="FILE.json", help="output (default: FILE.reach.json next to the CSV)")
    parser.add_argument("--steps", type=int, help="control steps of 50 ms (default: the run's evaluation.steps)")
    parser.add_argument("--controller", default="neat_pa+neat_aa_working", metavar="COMBINATION",
                        help=f"reference, or PA+AA with PA in {{{', '.join(PA_SOURCES)}}}, AA in "
                             f"{{{', '.join(AA_SOURCES)}}} (default: neat_pa+neat_aa_working)")
    parser.set_defaults(run=reach)


def show(args):
    """A short summary of a run: config, stages done, best fitness per controller, reach summaries, figures."""
    print(runfolder.summary(args.run_dir))
    return 0


def add_show(subparsers):
    parser = subparsers.add_parser("show", help="summarise a run folder", description=show.__doc__)
    parser.add_argument("run_dir", metavar="RUN_DIR", help="a run folder")
    parser.set_defaults(run=show)


def config_doc(args):
    """Print the Markdown table of every config key of an experiment kind, with its default and meaning."""
    print(experiment_config.key_table(args.experiment), end="")
    return 0


def add_config_doc(subparsers):
    parser = subparsers.add_parser("config-doc", help="print the table of config keys (Markdown)",
                                   description=config_doc.__doc__)
    parser.add_argument("--experiment", default="reach", choices=sorted(experiment_config.EXPERIMENTS), help="experiment kind")
    parser.set_defaults(run=config_doc)


def arm_demo(args):
    """Draw the arm and its muscles at a few postures, hand tracks of a short rollout, and the muscle curves."""
    out = pathlib.Path(args.out)
    p = jaxarm.default_params()
    background = 0.1  # co-contraction under every pattern: it keeps the arm off its stops
    patterns = {
        "shoulder flexor (1) at 0.4": {0: 0.4},
        "elbow flexors (3, 5) at 0.3": {2: 0.3, 4: 0.3},
        "elbow-wrist flexor (9) at 0.4": {8: 0.4},
        "extensors (2, 4, 6, 8) at 0.3": {1: 0.3, 3: 0.3, 5: 0.3, 7: 0.3},
        "all at 0.2 (co-contraction)": {i: 0.2 for i in range(9)},
    }
    excitations = np.full((len(patterns), 9), background, np.float32)
    for row, pattern in enumerate(patterns.values()):
        for muscle, level in pattern.items():
            excitations[row, muscle] = level
    seconds = 2.0
    steps = int(round(seconds / float(p.control_interval_s)))
    start = jaxarm.rest_state(p)
    simulate = jax.jit(jax.vmap(lambda e: jaxarm.rollout(p, start, jnp.tile(e, (steps, 1)))))
    tracks = simulate(jnp.asarray(excitations))
    thetas = np.concatenate([np.broadcast_to(np.asarray(start.theta), (len(patterns), 1, 3)),
                             np.asarray(tracks.theta)], axis=1)

    lower, upper = (np.asarray(x) for x in jaxarm.joint_limits(p))
    postures = np.stack([np.asarray(p.reference_posture_rad), lower + 0.15 * (upper - lower),
                         lower + 0.85 * (upper - lower), thetas[-1, -1]])
    activations = np.stack([np.zeros(9), np.zeros(9), np.zeros(9), np.asarray(tracks.activation[-1, -1])])
    titles = ["reference posture", "near the lower joint limits", "near the upper joint limits",
              f"after {seconds:.0f} s of co-contraction 0.2"]
    paths = [
        plot.plot_postures(p, postures, out / "postures.png", activations, titles),
        plot.plot_endpoint_tracks(p, list(thetas), out / "endpoint_tracks.png",
                                  labels=[f"{name}, others {background}" for name in patterns]),
        plot.plot_muscle_curves(out / "muscle_curves.png"),
    ]
    for path in paths:
        print(path)
    return 0


def add_arm_demo(subparsers):
    parser = subparsers.add_parser("arm-demo", help="draw the arm, a short rollout and the muscle curves (PNG)",
                                   description=arm_demo.__doc__)
    parser.add_argument("--out", default="runs/arm-demo", help="folder for the PNG files (default: runs/arm-demo)")
    parser.set_defaults(run=arm_demo)


def build_parser():
    parser = argparse.ArgumentParser(prog="python -m experiments", description=__doc__.splitlines()[0])
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="SUBCOMMAND")
    for add in (add_run, add_list, add_reach, add_show, add_config_doc, add_arm_demo):
        add(subparsers)
    compile_cache.add_argument(parser, subparsers.choices.values())
    return parser


def main(argv=None):
    args = build_parser().parse_args(sys.argv[1:] if argv is None else argv)
    compile_cache.configure(args)
    cpu_devices.configure()
    try:
        return args.run(args)
    except (ConfigError, UsageError, RunError, SharesIncomplete) as error:
        print(f"python -m experiments {args.command}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # (a run says where it stopped and how to continue; see `run`)
        print(f"python -m experiments {args.command}: stopped (Ctrl-C)", file=sys.stderr)
        return INTERRUPTED

"""The command line end to end on the shipped smoke config (every stage of a reach run on toy sizes): run,
reach, show, list, config-doc, and the errors a user can make."""

import contextlib
import io
import dataclasses
import json
import os
import pathlib
import re
import signal
import subprocess
import sys

import numpy as np
import pytest

from experiments import cli, runner
from experiments import config as experiment_config
from experiments import features, reach_experiment, reach_metrics, runfolder, training
from experiments.datasets import Dataset

PNG = b"\x89PNG\r\n\x1a\n"
ROOT = pathlib.Path(__file__).resolve().parent.parent


def run_cli(*argv):
    """(exit status, stdout, stderr) of `python -m experiments ARGV`, in process."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = cli.main([str(a) for a in argv])
    return status, out.getvalue(), err.getvalue()


# `python -m experiments` with Ctrl-C raising KeyboardInterrupt as in a terminal, also where the tests run in
# the background of a shell, whose children start with SIGINT ignored (Python then installs no handler)
AS_IN_A_TERMINAL = ("import runpy, signal; signal.signal(signal.SIGINT, signal.default_int_handler); "
                    "runpy.run_module('experiments', run_name='__main__', alter_sys=True)")


def start_process(*argv, cwd, ctrl_c=False):
    """`python -m experiments ARGV` started in a subprocess that imports this checkout (stdout, stderr: text
    pipes, unbuffered so that progress lines arrive as they are printed); ctrl_c: for sending it SIGINT."""
    env = dict(os.environ, PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1")  # with the session's compile cache
    command = ["-c", AS_IN_A_TERMINAL] if ctrl_c else ["-m", "experiments"]
    return subprocess.Popen([sys.executable, *command, *map(str, argv)], cwd=cwd, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def finish(process) -> tuple[int, str, str]:
    out, err = process.communicate(timeout=600)
    return process.returncode, out, err


# --seed and --set as a user gives them; they change the config but not the results (one start posture: the
# reference posture, whatever the seed of the random ones; the paper's Angle-Activation net is enabled, but no
# combination uses it, so it is not trained)
OVERRIDES = ["seed=0", "evaluation.starts_seed=778", "controllers.angle_activation_paper.enabled=true"]


@pytest.fixture(scope="module")
def smoke_sessions(tmp_path_factory):
    """The smoke run as a user runs it: started with --seed and --set, stopped by Ctrl-C once its second
    generation line is printed (so the first generation is in its state: the line is printed before), then
    continued with --resume alone. ((status, stdout, stderr) of each session)."""
    folder = tmp_path_factory.mktemp("runs") / "smoke"
    process = start_process("run", "smoke", "--out", folder, "--seed", 0, *[f"--set={a}" for a in OVERRIDES[1:]],
                            cwd=folder.parent, ctrl_c=True)
    printed = []
    for line in process.stdout:
        printed.append(line)
        if sum(" gen " in line for line in printed) == 2:
            process.send_signal(signal.SIGINT)
            break
    status, rest, err = finish(process)
    first = (status, "".join(printed) + rest, err)
    second = finish(start_process("run", "smoke", "--out", folder, "--resume", cwd=folder.parent))
    assert second[0] == 0, second[2]
    return folder, first, second


@pytest.fixture(scope="module")
def smoke(smoke_sessions):
    """(folder, stdout of both sessions, metrics) of the smoke run."""
    folder, first, second = smoke_sessions
    return folder, first[1] + second[1], json.loads((folder / "metrics.json").read_text())


def generations(lines, stage):
    """{generation: line} of a training stage's progress lines (a generation printed just before a Ctrl-C may be
    printed again by --resume, the same line)."""
    pattern = rf"\[{stage}\] gen +(\d+) \| best [\d.]+ \| mean [\d.]+ \| species +\d+ \| hidden [\d.]+"
    return {int(m[1]): line for line in lines if (m := re.match(pattern, line))}


def test_run_prints_one_line_per_generation_a_line_per_stage_and_the_results(smoke):
    folder, out, metrics = smoke
    lines = out.splitlines()
    assert list(generations(lines, "position_angle 0_regression")) == [0, 1, 2]
    assert list(generations(lines, "angle_activation_working 0_closed_loop")) == [0, 1]
    log = (folder / "log.txt").read_text().splitlines()  # the same lines with every number
    assert list(generations(log, "position_angle 0_regression")) == [0, 1, 2]
    assert all("eval" in l and "champion wmse" in l and "nrmse" in l
               for l in generations(log, "position_angle 0_regression").values())
    assert all("held_fraction" in l for l in generations(log, "angle_activation_working 0_closed_loop").values())
    for line in lines:  # no line wraps in a terminal (the folder's path aside)
        assert len(line.replace(str(folder), "DIR")) < runfolder.PROGRESS_WIDTH, line
    assert lines.count("[train] not trained: angle_activation_paper (enabled, but no combination in "
                       "evaluation.combinations uses it)") == 2  # in each session
    assert lines[-2:] == [f"results: {folder / 'metrics.json'} (every progress line in full: {folder / 'log.txt'})",
                          f"to look at them: python -m experiments show {folder}"]
    for stage, record in metrics["stages"].items():
        assert f"stage {stage}: {record['wall_s']:.1f} s" in lines
    table = lines.index(next(l for l in lines if l.startswith("combination")))
    assert [l.split()[0] for l in lines[table + 1:table + 3]] == ["reference", "neat_pa+neat_aa_working"]
    printed = [pathlib.Path(l) for l in lines if l.endswith(".png")]  # in the session that finished
    assert printed == [folder / p for p in metrics["figures"]] and len(printed) == 7
    for path in printed:
        assert path.read_bytes()[:8] == PNG


def test_the_run_folder_holds_config_datasets_checkpoints_genomes_and_evaluations(smoke):
    import jaxarm
    from experiments import datasets
    from jaxneat import load_checkpoint, load_genome

    folder, _, metrics = smoke
    assert (folder / "config.toml").read_text() == (cli.CONFIGS / "smoke.toml").read_text()
    config = runner.config_as_run(folder)
    assert config == experiment_config.resolve((cli.CONFIGS / "smoke.toml").read_text(), assignments=OVERRIDES)
    p = jaxarm.default_params()
    rebuilt = datasets.position_angle_paper(p, **dataclasses.asdict(config.datasets.position_angle))
    saved = Dataset.load(folder / "datasets" / "position_angle")
    np.testing.assert_array_equal(saved.inputs, rebuilt.inputs)
    assert saved.meta == json.loads(json.dumps(rebuilt.meta))
    assert Dataset.load(folder / "datasets" / "closed_loop_reaches").size == \
        metrics["datasets"]["closed_loop_reaches"]["num_samples"]
    assert list(metrics["datasets"]) == ["position_angle", "closed_loop_reaches"]  # only the sets a stage uses
    for name, stages in (("position_angle", ["0_regression", "1_regression"]),
                         ("angle_activation_working", ["0_closed_loop"])):
        history = json.loads((folder / "controllers" / f"{name}.history.json").read_text())
        assert len(history) == metrics["controllers"][name]["generations"]
        state = load_checkpoint(folder / "checkpoints" / f"{name}.{stages[-1]}.npz")
        assert state.generation == len(history)
        genome = load_genome(folder / "controllers" / f"{name}.genome.json")
        assert genome == load_genome(folder / "controllers" / f"{name}.{stages[-1]}.genome.json")
        assert genome.fitness == state.best_genome.fitness == metrics["controllers"][name]["best_fitness"]
        assert features.load(folder / "controllers" / f"{name}.features.json") == reach_experiment.make_features(
            name, config, p)
    n = metrics["evaluation"]["n_reaches"]
    with np.load(folder / "evaluation" / "reference.npz") as saved:
        assert saved["error_m"].shape == (8, n) and saved["figure_theta"].shape == (9, 3)
        rows = metrics["reach"]["reference"]["targets"]
        np.testing.assert_allclose(saved["error_m"][-1], [r["final_error_m"] for r in rows])


def test_metrics_json_follows_the_documented_schema(smoke):
    folder, _, m = smoke
    assert m["format"] == "experiments-metrics" and m["version"] == 1
    assert (m["experiment"], m["config_name"], m["seed"], m["complete"]) == ("reach", "smoke", 0, True)
    assert m["wall_s"] == pytest.approx(sum(s["wall_s"] for s in m["stages"].values()))
    assert list(m["stages"]) == [
        "datasets.position_angle", "datasets.closed_loop_reaches", "train.position_angle.0_regression",
        "train.position_angle.1_regression", "train.angle_activation_working.0_closed_loop", "evaluate", "figures"]
    for c in m["controllers"].values():
        for key, kind in (("best_fitness", float), ("generations", int), ("hidden_nodes", int),
                          ("enabled_connections", int), ("train_wall_s", float), ("eval_s", float),
                          ("reproduction_s", float), ("pop_size", int), ("genome", str), ("stages", list)):
            assert isinstance(c[key], kind), key
        assert 0 <= c["best_fitness"] <= 1 and c["generations"] == sum(s["generations"] for s in c["stages"])
        assert c["best_fitness"] == c["stages"][-1]["best_fitness"]
    assert [s["generations"] for s in m["controllers"]["position_angle"]["stages"]] == [3, 2]
    assert set(m["controllers"]["position_angle"]["stages"][0]["components"]) == {"wmse", "nrmse", "nonfinite"}
    assert set(m["controllers"]["angle_activation_working"]["stages"][0]["components"]) == {
        "mean_final_error_m", "held_fraction", "nonfinite"}
    e = m["evaluation"]
    assert (e["n_targets"], e["n_starts"], e["n_reaches"], e["steps"], e["hold_steps"]) == (3, 1, 3, 8, 3)
    training = np.concatenate([np.reshape(Dataset.load(folder / "datasets" / "position_angle").meta["params"]
                                          ["targets_m"], (-1, 2)),
                               Dataset.load(folder / "datasets" / "closed_loop_reaches").targets])
    held_out = np.asarray(e["targets_m"])
    assert np.linalg.norm(held_out[:, None] - training[None], axis=-1).min() >= 0.01  # disjoint
    for name in ("reference", "neat_pa+neat_aa_working"):
        r = m["reach"][name]
        assert set(r["summary"]) == {"success_rate", "median_error_m", "mean_error_m", "p95_error_m", "n"}
        assert {"final_success_rate", "reached_rate", "median_min_error_m", "median_steps_to_1cm",
                "median_final_speed_mps", "jitter_m"} <= set(r["diagnostics"])
        assert len(r["targets"]) == r["summary"]["n"] == 3
        assert r["summary"]["success_rate"] == pytest.approx(np.mean([t["success"] for t in r["targets"]]))
        assert r["summary"]["median_error_m"] == pytest.approx(np.median([t["final_error_m"] for t in r["targets"]]))
        for row in r["targets"]:
            assert set(row) == {"x", "y", "final_error_m", "min_error_m", "final_speed_mps", "steps_to_1cm",
                                "success", "start"}
            assert row["min_error_m"] <= row["final_error_m"]


def write_csv(path, rows, header="x,y"):
    path.write_text("\n".join([header] + [f"{x},{y}" for x, y in rows]) + "\n")
    return path


def test_reach_writes_the_documented_json_and_agrees_with_the_evaluation(smoke, tmp_path):
    folder, _, m = smoke
    # the held-out targets and the figure target: the batch the evaluation ran, from the same start posture
    targets = m["evaluation"]["targets_m"] + [list(reach_experiment.figure_target(training.arm_params(
        runner.config_as_run(folder)), runner.config_as_run(folder)))]
    csv = write_csv(tmp_path / "targets.csv", targets)
    status, out, err = run_cli("reach", folder, "--targets", csv)
    assert status == 0, err
    out_path = tmp_path / "targets.reach.json"
    assert out.splitlines()[-1] == str(out_path)
    result = json.loads(out_path.read_text())
    assert {"targets", "summary"} <= set(result) and result["controller"] == "neat_pa+neat_aa_working"
    assert set(result["summary"]) == {"success_rate", "median_error_m", "mean_error_m", "p95_error_m", "n",
                                      "n_unreachable"}
    assert (result["summary"]["n"], result["summary"]["n_unreachable"]) == (4, 0)
    assert isinstance(result["summary"]["success_rate"], float) and result["reachable_tolerance_m"] == 0.001
    for row, (x, y) in zip(result["targets"], targets):
        assert set(row) == {"x", "y", "final_error_m", "min_error_m", "final_speed_mps", "steps_to_1cm", "success",
                            "reachable"}
        assert row["reachable"] is True
        assert (row["x"], row["y"]) == pytest.approx((x, y))
        assert isinstance(row["final_error_m"], float) and isinstance(row["success"], bool)
        assert row["steps_to_1cm"] is None or isinstance(row["steps_to_1cm"], int)
    for row, evaluated in zip(result["targets"], m["reach"]["neat_pa+neat_aa_working"]["targets"]):
        assert row["final_error_m"] == pytest.approx(evaluated["final_error_m"], rel=1e-5, abs=1e-7)
        assert row["success"] == evaluated["success"]
    status, _, _ = run_cli("reach", folder, "--targets", csv, "--out", tmp_path / "o.json", "--steps", 8,
                           "--controller", "reference")
    assert status == 0
    result = json.loads((tmp_path / "o.json").read_text())
    assert (result["steps"], result["controller"]) == (8, "reference")
    for row, evaluated in zip(result["targets"], m["reach"]["reference"]["targets"]):
        assert row["final_error_m"] == pytest.approx(evaluated["final_error_m"], rel=1e-5, abs=1e-7)


@pytest.mark.parametrize("content, message", [
    ("x;y\n0.1;0.2\n", "line 1: expected the header x,y"),
    ("", "line 1: expected the header x,y"),
    ("x,y\n0.1,0.2\n0.3\n", "line 3: expected two numbers x,y in m, got '0.3'"),
    ("x,y\n0.1,zero\n", "line 2: expected two numbers x,y in m"),
    ("x,y\n0.1,0.2,0.3\n", "line 2: expected two numbers"),
    ("x,y\nnan,0.2\n", "line 2: the target must be finite"),
    ("x,y\n\n", "no targets after the header"),
])
def test_reach_rejects_a_bad_csv_naming_the_line(smoke, tmp_path, content, message):
    csv = tmp_path / "bad.csv"
    csv.write_text(content)
    status, _, err = run_cli("reach", smoke[0], "--targets", csv)
    assert status == 2 and message in err and str(csv) in err


def test_a_targets_csv_with_a_byte_order_mark_reads_as_without(tmp_path):
    text = "x,y\r\n0.1,0.2\r\n-0.3,0.4\r\n"  # as a spreadsheet program saves "CSV UTF-8"
    (tmp_path / "bom.csv").write_bytes(b"\xef\xbb\xbf" + text.encode())
    (tmp_path / "plain.csv").write_bytes(text.encode())
    assert cli.read_targets(tmp_path / "bom.csv") == cli.read_targets(tmp_path / "plain.csv") == [(0.1, 0.2),
                                                                                                 (-0.3, 0.4)]
    (tmp_path / "latin1.csv").write_bytes("x,y\n0,5\n# \xe9\n".encode("latin-1"))
    with pytest.raises(cli.UsageError, match="latin1.csv: not UTF-8 text"):
        cli.read_targets(tmp_path / "latin1.csv")


def test_reach_errors(smoke, tmp_path):
    csv = write_csv(tmp_path / "t.csv", [(0.0, 0.4)])
    status, _, err = run_cli("reach", smoke[0], "--targets", csv, "--steps", 2)
    assert status == 2 and "--steps must be >= evaluation.hold_steps (3)" in err
    status, _, err = run_cli("reach", smoke[0], "--targets", csv, "--controller", "neat_pa+neat_aa_paper")
    assert status == 2 and "no trained angle_activation_paper controller" in err
    status, _, err = run_cli("reach", tmp_path, "--targets", csv)
    assert status == 2 and "not a run folder" in err
    status, _, err = run_cli("reach", smoke[0], "--targets", tmp_path / "missing.csv")
    assert status == 2 and "missing.csv" in err


def test_show_summarises_the_run(smoke):
    folder, _, m = smoke
    status, out, _ = run_cli("show", folder)
    assert status == 0
    assert out.startswith(f"run smoke (reach, seed 0) in {folder}: complete")
    assert f"config: {cli.CONFIGS / 'smoke.toml'}, overrides: {', '.join(OVERRIDES)}\n" in out
    assert "stages done: datasets.position_angle (" in out and "figures (" in out
    for name, c in m["controllers"].items():
        assert f"{name}: best fitness {c['best_fitness']:.4f} ({c['fitness']}), {c['generations']} generations" in out
        hidden = f"{c['hidden_nodes']} hidden node{'' if c['hidden_nodes'] == 1 else 's'}, "
        assert re.search(rf"{name}: .* of population {c['pop_size']}, {hidden}\d+ enabled connections, ", out)
    assert "reach: 3 held-out targets x 1 start posture(s), 8 steps" in out
    assert re.search(r"^reference +[\d.]+ ", out, flags=re.M) and str(folder / "figures" / "reach_errors.png") in out


def test_list_shows_every_shipped_config_with_kind_and_description():
    status, out, _ = run_cli("list")
    lines = out.splitlines()
    assert status == 0 and len(lines) == len(cli.shipped_configs())
    for line, path in zip(lines, cli.shipped_configs()):
        config = experiment_config.parse_text(path.read_text())
        assert line.split()[:2] == [path.stem, config.experiment] and line.endswith(config.description)


def test_config_doc_prints_the_key_table():
    status, out, _ = run_cli("config-doc")
    assert status == 0 and out == experiment_config.key_table("reach")


def test_run_errors_are_one_line_with_status_2(smoke, tmp_path):
    status, _, err = run_cli("run", "nonexistent")
    shipped = ", ".join(path.stem for path in cli.shipped_configs())
    assert status == 2 and f"no shipped config of that name (shipped: {shipped})" in err
    status, _, err = run_cli("run", "smoke", "--out", smoke[0])
    assert status == 2 and "exists and is not empty: pass --resume" in err
    status, _, err = run_cli("run", "smoke", "--out", tmp_path / "new", "--resume")
    assert status == 2 and "holds no run" in err
    status, _, err = run_cli("run", "smoke", "--out", smoke[0], "--resume", "--set", "evaluation.n_targets=4")
    assert status == 2 and "the config differs from the one" in err and "evaluation.n_targets" in err
    status, _, err = run_cli("run", "smoke", "--set", "evaluation.n_targest=4")
    assert status == 2 and err.strip() == ("python -m experiments run: error: evaluation.n_targest: unknown key "
                                           "(did you mean n_targets?)")
    bad = tmp_path / "bad.toml"
    bad.write_text("[evaluation\n")
    status, _, err = run_cli("run", bad)
    assert status == 2 and "not valid TOML" in err


def test_resume_of_a_finished_run_skips_every_stage(smoke):
    folder, _, metrics = smoke
    status, out, err = run_cli("run", "smoke", "--out", folder, "--resume")  # the run's --seed / --set: recorded
    assert status == 0, err
    for stage in metrics["stages"]:
        assert f"stage {stage}: done before, skipped" in out
    assert json.loads((folder / "metrics.json").read_text())["reach"] == metrics["reach"]
    status, _, err = run_cli("run", "smoke", "--out", folder, "--resume", "--set", OVERRIDES[1])  # repeated: the same
    assert status == 0, err
    assert json.loads((folder / "metrics.json").read_text())["overrides"] == OVERRIDES


def test_ctrl_c_saves_the_state_and_says_in_one_line_how_to_continue(smoke_sessions):
    folder, (status, out, err), (_, resumed, _) = smoke_sessions
    assert status == 130 and err.count("\n") == 1, err  # no traceback
    command = f"python -m experiments run smoke --out {folder} --resume"
    stopped = re.fullmatch(r"python -m experiments run: stopped (in stage (\S+)(?: at generation (\d+) \((\d+) of its "
                           rf"\d+ done(?:, saved in (\S+))?\))?|between stages); to continue: {re.escape(command)}\n",
                           err)
    assert stopped, err
    where, stage, generation, done, checkpoint = stopped.groups()
    assert f"stopped by the user {where}\n" in (folder / "log.txt").read_text()
    if checkpoint:  # a NEAT stage with generations done: --resume continues from them
        assert checkpoint == f"checkpoints/{stage.split('.', 1)[1]}.npz" and int(done) > 0
        name, key = stage.split(".")[1:]
        assert f"[{name} {key}] resumed from {checkpoint} at generation {generation}" in resumed
        printed = generations(out.splitlines(), f"{name} {key}")
        assert set(printed) <= set(range(int(generation) + 1))  # the last one printed may not be saved
        assert int(generation) - 1 in printed
    assert "Traceback" not in out + err


def test_resume_refuses_another_config_naming_the_keys(smoke):
    folder = smoke[0]
    status, _, err = run_cli("run", "smoke", "--out", folder, "--resume", "--set", "evaluation.starts_seed=779")
    assert status == 2 and err.strip().endswith("the config differs from the one "
                                                f"{folder} was run with, at: evaluation.starts_seed")
    status, _, err = run_cli("run", "quick", "--out", folder, "--resume")
    assert status == 2 and re.search(r"was run with, at: .*controllers\.angle_activation_working\.neat\.pop_size", err)
    status, _, err = run_cli("run", "table1", "--out", folder, "--resume")
    assert status == 2 and err.strip() == (
        f"python -m experiments run: error: --resume: the overrides {folder} was run with ({' '.join(OVERRIDES)}) "
        f"do not apply to {cli.CONFIGS / 'table1.toml'}: --set evaluation.starts_seed: evaluation: unknown key")


def test_default_run_folders(tmp_path, monkeypatch):
    monkeypatch.setattr(cli, "RUNS", tmp_path / "runs")
    assert cli.default_folder("quick", 3, resume=False) == tmp_path / "runs" / "quick-seed3"
    with pytest.raises(cli.UsageError, match="--resume: no run folder"):
        cli.default_folder("quick", 3, resume=True)
    (tmp_path / "runs" / "quick-seed3").mkdir(parents=True)
    (tmp_path / "runs" / "quick-seed3" / "metrics.json").write_text("{}")
    assert cli.default_folder("quick", 3, resume=False) == tmp_path / "runs" / "quick-seed3-2"
    assert cli.default_folder("quick", 3, resume=True) == tmp_path / "runs" / "quick-seed3"


def test_file_system_errors_are_one_line_with_status_2_before_any_work(tmp_path):
    a_file = tmp_path / "a_file"
    a_file.write_text("")
    (tmp_path / "t.csv").write_text("x,y\n0.1,0.3\n")
    truncated = tmp_path / "truncated"
    truncated.mkdir()
    (truncated / "metrics.json").write_text('{"format": "experiments-metrics", "version": 1, "stag')
    cases = [  # /sys and a path below a regular file refuse writes even to root (the tests may run as root)
        (["run", "smoke", "--out", "/sys/newrun"], "/sys/newrun: cannot create the run folder there"),
        (["run", "smoke", "--out", a_file / "run"], f"cannot create the run folder there ({a_file} is a file"),
        # RUN_DIR is no run folder either: the --out error comes first, so it is checked before the simulation
        (["reach", tmp_path, "--targets", "t.csv", "--out", "/sys/t.json"], "--out /sys/t.json: cannot write there"),
        (["show", truncated], f"{truncated / 'metrics.json'}: not valid JSON"),
    ]
    processes = [start_process(*argv, cwd=tmp_path) for argv, _ in cases]  # side by side: each is mostly start-up
    for (argv, message), process in zip(cases, processes):
        status, out, err = finish(process)
        assert (status, out) == (2, ""), (argv, err)
        assert err.count("\n") == 1 and err.startswith(f"python -m experiments {argv[0]}: error: ") and message in err, \
            (argv, err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file", "t.csv", "truncated"]  # nothing written
    # the other ways a path can be unusable (in process: the same code after the start-up)
    for argv, message in [
        (["run", "smoke", "--out", a_file], f"{a_file}: is a file, not a run folder"),
        (["reach", tmp_path, "--targets", tmp_path / "t.csv", "--out", a_file / "t.json"],
         f"--out {a_file / 't.json'}: {a_file} is a file, not a folder"),
        (["reach", tmp_path, "--targets", tmp_path / "t.csv", "--out", tmp_path], f"--out {tmp_path}: is a folder"),
        (["show", a_file], f"{a_file}: no metrics.json (not a run folder)"),
    ]:
        (truncated / "metrics.json").write_text("[1]")
        status, out, err = run_cli(*argv)
        assert (status, out) == (2, "") and err.count("\n") == 1 and message in err, (argv, err)
    status, _, err = run_cli("show", truncated)
    assert status == 2 and 'not the metrics of a run (no "format": "experiments-metrics")' in err


def test_reach_flags_unreachable_targets_and_reads_a_csv_with_a_byte_order_mark(smoke, tmp_path):
    folder, _, m = smoke
    held_out = m["evaluation"]["targets_m"]
    rows = [held_out[0], (5.0, 5.0), held_out[1], (-3.0, 0.0), held_out[2]]
    text = "\r\n".join(["x,y"] + [f"{x!r},{y!r}" for x, y in rows]) + "\r\n"
    (tmp_path / "targets.csv").write_bytes(b"\xef\xbb\xbf" + text.encode())  # as spreadsheet programs save it
    status, out, err = finish(start_process("reach", folder, "--targets", "targets.csv", "--controller", "reference",
                                            cwd=tmp_path))
    assert status == 0, err
    assert err == ("python -m experiments reach: warning: 2 of 5 targets are out of the arm's reach (no posture "
                   "inside the joint limits puts the hand within 1 mm), left out of the summary: (5, 5), (-3, 0) m\n")
    result = json.loads((tmp_path / "targets.reach.json").read_text())
    assert [row["reachable"] for row in result["targets"]] == [True, False, True, False, True]
    reachable = [row for row in result["targets"] if row["reachable"]]
    summary = result["summary"]
    assert (summary["n"], summary["n_unreachable"]) == (3, 2)
    assert summary["success_rate"] == pytest.approx(np.mean([row["success"] for row in reachable]))
    assert summary["mean_error_m"] == pytest.approx(np.mean([row["final_error_m"] for row in reachable]))
    # the reachable ones are the held-out targets: the same reaches as the evaluation's
    for row, evaluated in zip(reachable, m["reach"]["reference"]["targets"]):
        assert row["final_error_m"] == pytest.approx(evaluated["final_error_m"], rel=1e-5, abs=1e-7)
    assert out.splitlines()[0].startswith(f"reference: held {100 * summary['success_rate']:.1f} % of 3 reachable "
                                          "targets, median ")
    (tmp_path / "away.csv").write_text("x,y\n5,5\n")
    status, _, err = run_cli("reach", folder, "--targets", tmp_path / "away.csv")
    assert status == 2 and "none of the 1 targets is within the arm's reach" in err
    # the error names a point the arm does reach, the workspace's nearest to the target
    (nearest,) = re.findall(r"nearest to the first, \(5, 5\) m, is \((-?[\d.]+), (-?[\d.]+)\) m", err)
    nearest = np.array(nearest, float)
    p = training.arm_params(reach_experiment.config_of(folder))
    assert reach_metrics.reachable(p, nearest[None])[0]
    ahead = nearest + 0.01 * (np.array([5.0, 5.0]) - nearest) / np.linalg.norm(np.array([5.0, 5.0]) - nearest)
    assert not reach_metrics.reachable(p, ahead[None])[0]  # a centimetre further towards the target is out of reach

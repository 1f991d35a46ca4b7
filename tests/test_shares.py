"""A sweep divided among processes (experiments.shares): every run in exactly one share, done-files, waiting
for them with a timeout that names what is missing; through the command line, a tiny table1 divided among
two local processes merges into the one-process run's complete table, and a process killed mid-share
resumes alone and the merge completes."""

import json
import os
import pathlib
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from experiments.cli import main
from experiments.datasets import Dataset
from experiments.shares import Share, SharesIncomplete, check_coordinator, done, mark_done, wait_for_shares
from experiments.table1 import PositionActivationTask
from rounding import SHAPE_ATOL

ROOT = pathlib.Path(__file__).resolve().parent.parent


def test_the_shares_cover_every_run_once():
    for total in (0, 1, 5, 12):
        for count in (1, 2, 3, 7):
            runs = [run for index in range(count) for run in Share(index, count).runs(total)]
            assert sorted(runs) == list(range(total))
    assert Share(1, 3).runs(8) == [1, 4, 7]


def test_bad_shares_and_coordinators_are_errors():
    with pytest.raises(ValueError, match="--process-id: expected an integer in 0 .. 1, got 2"):
        Share(2, 2)
    with pytest.raises(ValueError, match="--num-processes"):
        Share(0, 0)
    assert check_coordinator("10.0.0.1:12345") == "10.0.0.1:12345"
    for bad in ("10.0.0.1", ":12345", "host:0", "host:port", "host:70000"):
        with pytest.raises(ValueError, match="--coordinator: expected HOST:PORT"):
            check_coordinator(bad)


def test_waiting_returns_every_share_or_names_the_missing_ones(tmp_path):
    said = []
    mark_done(tmp_path, Share(0, 3), {"runs": [0, 3]})
    mark_done(tmp_path, Share(2, 3), {"runs": [2]})
    assert done(tmp_path, Share(1, 3)) is None
    with pytest.raises(SharesIncomplete, match=r"process\(es\) \[1\] were not done after 0.05 s .*process 1: "
                                               r"resume 1"):
        wait_for_shares(tmp_path, 3, 0.05, said.append, lambda i: f"resume {i}", poll_s=0.01)
    assert said == ["waiting for the shares of process(es) [1] (up to 0.05 s)"]
    mark_done(tmp_path, Share(1, 3), {"runs": [1]})
    found = wait_for_shares(tmp_path, 3, 0.05, said.append, str, poll_s=0.01)
    assert [f["runs"] for f in found] == [[0, 3], [1], [2]] and [f["process"] for f in found] == [0, 1, 2]


# A tiny table1 sweep through the command line: one process, and divided among two local processes.
TINY = """experiment = "table1"
description = "tiny"
sizes = [12, 16]
seeds = 2
generations = 20
[run]
checkpoint_every = 1
[dataset]
n_targets = 4
iterations = 100
[figures]
enabled = false
"""
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}


def command(config, out, *flags):
    return [sys.executable, "-m", "experiments", "run", str(config), "--out", str(out), *flags]


def divided(config, out, i, *flags):
    return command(config, out, "--num-processes", "2", "--process-id", str(i), "--wait", "300", *flags)


def finish(process):
    output, _ = process.communicate(timeout=600)
    assert process.returncode == 0, output
    return output


def start(argv):
    return subprocess.Popen(argv, env=ENV, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


@pytest.fixture(scope="module")
def sweeps(tmp_path_factory):
    """The tiny sweep in one process, and divided among two (both started at once)."""
    tmp = tmp_path_factory.mktemp("sweeps")
    config = tmp / "tiny.toml"
    config.write_text(TINY)
    processes = [start(command(config, tmp / "one"))] + [start(divided(config, tmp / "two", i)) for i in (0, 1)]
    for process in processes:
        finish(process)
    return config, tmp / "one", tmp / "two"


def read(path):
    return json.loads(path.read_text())


def test_a_sweep_divided_among_two_processes_gives_the_complete_merged_table(sweeps):
    """The merged run folder has the one-process run's files and format; every run is there, in plan order;
    generation 0 (the same initial genomes, evaluated in a batch of other runs: another program) has the
    same fitness within float32 rounding."""
    _, one, two = sweeps
    assert read(two / "metrics.json")["complete"] and set(read(two / "metrics.json")) == set(read(one / "metrics.json"))
    assert read(two / "metrics.json")["stages"]["evolve"]["processes"] == 2
    assert [r["size"] for r in read(two / "metrics.json")["table1"]["rows"]] == [12, 16]
    table = lambda folder: [line.split("|")[1:3] for line in (folder / "table1.md").read_text().splitlines()
                            if line.startswith("| 1")]
    assert table(two) == table(one) == [[" 12 ", " 2 "], [" 16 ", " 2 "]]
    runs = lambda folder: read(folder / "history.json")["runs"]
    assert [(r["size"], r["seed"], len(r["history"])) for r in runs(two)] == \
        [(r["size"], r["seed"], 20) for r in runs(one)] == [(12, 0, 20), (12, 1, 20), (16, 0, 20), (16, 1, 20)]
    # The outputs move by at most SHAPE_ATOL, so sqrt(mse / reference_mse) by at most SHAPE_ATOL /
    # sqrt(reference_mse), and fitness 1 / (1 + that) (slope at most 1) by no more.
    task = PositionActivationTask(Dataset.load(one / "datasets" / "position_activation"))
    for a, b in zip(runs(one), runs(two)):
        assert abs(a["history"][0]["best_fitness"] - b["history"][0]["best_fitness"]) <= \
            SHAPE_ATOL / np.sqrt(task.reference_mse)
    shares = [read(two / "shares" / f"process{i}" / "done.json")["runs"] for i in (0, 1)]
    assert shares == [[0, 2], [1, 3]]


def test_a_process_killed_mid_share_resumes_alone_and_the_merge_completes(sweeps, tmp_path):
    """Process 1 is killed (SIGKILL) once it has checkpointed generation 2, and restarted with --resume while
    process 0 waits; the merged result is the uninterrupted divided run's, bit for bit (same programs)."""
    config, _, two = sweeps
    out = tmp_path / "killed"
    first = start(divided(config, out, 0))
    second = start(divided(config, out, 1))
    latest = out / "shares" / "process1" / "checkpoints" / "latest.json"
    while not (latest.exists() and read(latest)["generation"] >= 2):
        assert second.poll() is None, "process 1 ended before it could be killed"
        time.sleep(0.02)
    second.send_signal(signal.SIGKILL)
    second.wait()
    assert not (out / "shares" / "process1" / "done.json").exists()  # killed mid-share
    output = finish(start(divided(config, out, 1, "--resume")))
    assert "[process 1] [table1] resumed from checkpoints/gen" in output
    finish(first)
    assert read(out / "history.json") == read(two / "history.json")
    assert (out / "table1.md").read_text() == (two / "table1.md").read_text()


def test_bad_process_flags_are_one_line_errors(capsys, tmp_path):
    out = str(tmp_path / "x")
    for flags, message in ((["--num-processes", "2"], "--num-processes and --process-id: give both"),
                           (["--num-processes", "2", "--process-id", "2", "--out", out],
                            "--process-id: expected an integer in 0 .. 1, got 2"),
                           (["--coordinator", "host", "--num-processes", "2", "--process-id", "0", "--out", out],
                            "--coordinator: expected HOST:PORT"),
                           (["--num-processes", "2", "--process-id", "0"], "--out: a run divided among processes"),
                           (["--distributed", "--process-id", "0"], "--distributed: detects the cluster itself"),
                           (["--num-processes", "2", "--process-id", "1", "--out", out],
                            "divide their runs among processes, not this 'reach' config")):
        assert main(["run", "smoke", *flags]) == 2
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "x").exists()


def test_a_reach_run_of_two_seeds_divided_among_two_processes_completes(tmp_path):
    """Seed 0 in process 0, seed 1 in process 1 (each a complete run folder of its own); process 0 waits for
    seed 1 and writes the statistics over both seeds. (Only the Position-Angle network is trained, the
    cheapest: the division is what is tested.)"""
    out = tmp_path / "seeds"
    argv = lambda i: divided("smoke", out, i, "--set", "seeds=[0, 1]", "--set",
                             'evaluation.combinations=["reference", "neat_pa+classical"]')
    processes = [start(argv(i)) for i in (0, 1)]
    outputs = [finish(process) for process in processes]
    assert "[seed 1]" not in outputs[0] and "[seed 0]" not in outputs[1]  # each ran only its own seed
    metrics = read(out / "metrics.json")
    assert metrics["complete"] and [row["seed"] for row in metrics["per_seed"]] == [0, 1]
    for seed in (0, 1):
        seed_metrics = read(out / "seeds" / f"seed{seed}" / "metrics.json")
        assert seed_metrics["complete"] and seed_metrics["seed"] == seed
    assert "held % seed 0 | held % seed 1" in (out / "reach_seeds.md").read_text()

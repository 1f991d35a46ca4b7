"""The README and docs/ as a new user meets them: the Quickstart agrees with .ci/run, and every fenced python
block of README.md and docs/*.md runs as written, on its own, in a fresh Python process, and prints what it
promises."""

import os
import pathlib
import re
import subprocess
import sys
import textwrap

import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent


def quickstart_commands():
    text = (ROOT / "README.md").read_text()
    section = text.split("## Quickstart", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```bash\n(.*?)\n```", section, flags=re.S)


def test_quickstart_has_exactly_two_one_line_commands():
    commands = quickstart_commands()
    assert len(commands) == 2
    assert all("\n" not in c for c in commands)


def test_ci_runs_the_readme_test_command():
    test_command = quickstart_commands()[1]
    assert "pytest" in test_command
    ci_lines = (ROOT / ".ci" / "run").read_text().splitlines()
    assert test_command in ci_lines


def python_blocks(name: str) -> list[str]:
    """Every fenced python block of the file ``name`` (relative to the repo root), in order (indented ones too)."""
    text = (ROOT / name).read_text()
    return [textwrap.dedent(b) for b in re.findall(r"^[ \t]*```python\n(.*?)\n[ \t]*```", text, flags=re.S | re.M)]


def numbers(pattern, text):
    return [float(v) for v in re.findall(pattern, text)]


def check_arm_example(out):
    (error,) = numbers(r"largest torque error over 64 postures: ([\d.]+) N m", out)
    assert error < 0.1  # N m: the static optimisation converges to well within this of the wanted torque


def check_xor_run(out):
    assert re.search(r"^gen +0 \| best ", out, flags=re.M)  # the default reporter's line per generation
    (best,) = numbers(r"best genome: fitness ([\d.]+), \d+ hidden nodes", out)
    assert 3.0 < best <= 4.0  # 3.0 is every output at 0.5; 4.0 a perfect XOR


def check_drive_it_yourself(out):
    assert len(re.findall(r"^gen +\d+ \| best ", out, flags=re.M)) == 5
    match = re.search(r"champion: \[([^\]]*)\] fitness ([\d.]+)", out)
    assert match, out
    outputs = [float(v) for v in match.group(1).split()]
    assert len(outputs) == 4 and all(0 <= o <= 1 for o in outputs)  # the paper preset's sigmoid
    # The champion evaluated alone gives back the fitness the population evaluation gave it; the outputs are
    # printed to 3 decimals, so each squared error is off by at most about 2 * 0.0005.
    recomputed = 4 - sum((o - t) ** 2 for o, t in zip(outputs, (0, 1, 1, 0)))
    assert abs(recomputed - float(match.group(2))) < 4 * 2 * 0.0005 + 1e-4


def check_environment_run(out):
    match = re.search(r"best mean return ([\d.]+) after (\d+) generations", out)
    assert match, out
    # Rewards are in [0, 1] per step over at most 20 steps; a run that found nothing would print 0.
    assert 0 < float(match.group(1)) <= 20 and match.group(2) == "10"


def check_recurrent_run(out):
    match = re.search(r"best fitness ([\d.]+) after (\d+) generations", out)
    assert match, out
    # Constant outputs score at most about 0.5 (half the previous inputs are 1); memory is needed beyond it.
    assert 0.5 < float(match.group(1)) <= 1 and match.group(2) == "30"


def check_neat_batch(out):
    runs = re.findall(r"pop (\d+) seed (\d+): best fitness ([\d.]+), (\d+) generations", out)
    assert [(size, seed) for size, seed, _, _ in runs] == [("20", "0"), ("20", "1"), ("50", "0"), ("50", "1")]
    assert all(0 < float(fitness) <= 1 and generations == "10" for _, _, fitness, generations in runs)


def check_refinement(out):
    match = re.search(r"best MSE ([\d.]+) after 10 generations, (\d+) refined kept", out)
    assert match, out
    # The targets' variance is about 0.08: a useful fit is well below it.
    assert 0 <= float(match.group(1)) < 0.08
    assert int(match.group(2)) >= 1  # Adam on the MSE improves some species' best genome within 50 steps


def check_distributed_script(out):
    (best,) = numbers(r"^process 0 of 1: best fitness ([\d.]+)$", out.strip())
    assert 3.0 < best <= 4.0  # as the XOR run above


# One entry per python block of each documentation file, in order: (file, what it is, check of its stdout,
# code run after it in the same process to check its variables).
BLOCKS = [
    ("README.md", "jaxarm: batched simulation and static optimisation", check_arm_example,
     "assert tracks.theta.shape == (64, 10, 3) and hands.shape == (64, 10, 2)\n"
     "assert activations.shape == (64, 9)\n"
     "assert 0 <= float(activations.min()) and float(activations.max()) <= 1\n"),
    ("README.md", "jaxneat: XOR with NEAT.run", check_xor_run, ""),
    ("docs/jaxneat.md", "jaxneat: drive it yourself, one genome", check_drive_it_yourself, ""),
    ("docs/jaxneat.md", "jaxneat: a population in an environment", check_environment_run, ""),
    ("docs/jaxneat.md", "jaxneat: recurrent networks with memory", check_recurrent_run, ""),
    ("docs/jaxneat.md", "NEATBatch", check_neat_batch, ""),
    ("docs/jaxneat.md", "gradient refinement", check_refinement, ""),
    ("docs/distributed.md", "one population across processes, run alone", check_distributed_script, ""),
]
DOCUMENTS = ["README.md", *sorted(p.relative_to(ROOT).as_posix() for p in (ROOT / "docs").glob("*.md"))]


def test_every_python_block_has_a_check():
    for name in DOCUMENTS:
        assert len(python_blocks(name)) == sum(file == name for file, _, _, _ in BLOCKS), name


@pytest.mark.parametrize("index", range(len(BLOCKS)), ids=[what for _, what, _, _ in BLOCKS])
def test_python_block_runs_on_its_own(index, tmp_path):
    name, what, check, after = BLOCKS[index]
    position = sum(file == name for file, _, _, _ in BLOCKS[:index])
    script = tmp_path / "block.py"
    script.write_text(python_blocks(name)[position] + "\n\n" + after)
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    # A fresh interpreter in an empty folder: the block gets nothing this test process has imported or defined.
    # The timeout only stops a hung block; it is far above the blocks' run time on a loaded machine.
    done = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=900)
    assert done.returncode == 0, f"{name} block '{what}' failed:\n{done.stderr[-3000:]}"
    check(done.stdout)

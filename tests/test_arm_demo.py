"""`python -m experiments arm-demo` writes its figures and prints their paths."""

import subprocess
import sys

from experiments import cli


def test_arm_demo_writes_and_prints_three_pngs(tmp_path, capsys):
    assert cli.main(["arm-demo", "--out", str(tmp_path)]) == 0
    printed = capsys.readouterr().out.split()
    assert sorted(printed) == sorted(str(tmp_path / name) for name in
                                     ("postures.png", "endpoint_tracks.png", "muscle_curves.png"))
    for path in printed:
        with open(path, "rb") as handle:
            assert handle.read(8) == b"\x89PNG\r\n\x1a\n"


def test_cli_requires_a_subcommand():
    result = subprocess.run([sys.executable, "-m", "experiments"], capture_output=True, text=True)
    assert result.returncode == 2 and "SUBCOMMAND" in result.stderr

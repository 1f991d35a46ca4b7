"""The README's jaxarm section: its example code block runs as written, and the API it lists exists."""

import pathlib
import re

import jax.numpy as jnp

import jaxarm

ROOT = pathlib.Path(__file__).resolve().parent.parent


def jaxarm_section():
    text = (ROOT / "README.md").read_text()
    return text.split("<!-- section: jaxarm -->", 1)[1].split("<!-- end section: jaxarm -->", 1)[0]


def test_readme_example_runs(capsys):
    blocks = re.findall(r"```python\n(.*?)\n```", jaxarm_section(), flags=re.S)
    assert len(blocks) == 1
    namespace = {}
    exec(compile(blocks[0], "README.md (jaxarm example)", "exec"), namespace)
    assert namespace["tracks"].theta.shape == (64, 10, 3)
    assert namespace["hands"].shape == (64, 10, 2)
    activations = namespace["activations"]
    assert activations.shape == (64, 9) and float(activations.min()) >= 0 and float(activations.max()) <= 1
    assert float(jnp.abs(namespace["torques"] - namespace["wanted"]).max()) < 0.1  # N m
    assert "largest torque error over 64 postures" in capsys.readouterr().out


def test_every_function_in_the_api_table_exists():
    table = jaxarm_section().split("| group |", 1)[1].split("\n\n", 1)[0]
    names = set(re.findall(r"`([a-z_]+)\(", table)) | set(re.findall(r"`([A-Z][A-Za-z_]+)", table))
    assert len(names) > 30
    for name in names:
        target = jaxarm.plot if name in ("plot_postures", "plot_endpoint_tracks", "plot_muscle_curves",
                                         "draw_arm") else jaxarm
        assert hasattr(target, name), name

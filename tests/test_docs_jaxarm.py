"""docs/jaxarm.md: the API it lists exists (the README's jaxarm example runs in tests/test_readme.py)."""

import pathlib
import re

import jaxarm

ROOT = pathlib.Path(__file__).resolve().parent.parent


def jaxarm_doc():
    return (ROOT / "docs" / "jaxarm.md").read_text()


def test_every_function_in_the_api_table_exists():
    table = jaxarm_doc().split("| group |", 1)[1].split("\n\n", 1)[0]
    names = set(re.findall(r"`([a-z_]+)\(", table)) | set(re.findall(r"`([A-Z][A-Za-z_]+)", table))
    assert len(names) > 30
    for name in names:
        target = jaxarm.plot if name in ("plot_postures", "plot_endpoint_tracks", "plot_muscle_curves",
                                         "draw_arm") else jaxarm
        assert hasattr(target, name), name

"""jaxarm.plot writes real PNG files, and importing jaxarm does not import matplotlib."""

import subprocess
import sys

import numpy as np

import jaxarm as ja

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def assert_png(path, min_bytes=10_000):
    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE and len(data) > min_bytes


def test_every_figure_is_written_as_a_png(tmp_path):
    from jaxarm import plot

    p = ja.default_params()
    postures = np.stack([np.asarray(p.reference_posture_rad), np.radians([30.0, 20.0, 10.0])])
    track = np.linspace(postures[0], postures[1], 12)
    written = [
        plot.plot_postures(p, postures, tmp_path / "a" / "postures.png", activations=np.full((2, 9), 0.3)),
        plot.plot_endpoint_tracks(p, [track, track[::-1]], tmp_path / "tracks.png", labels=["out", "back"],
                                  targets=np.array([[0.1, 0.4]])),
        plot.plot_muscle_curves(tmp_path / "curves.png"),
    ]
    for path in written:
        assert_png(path)
    assert sorted(x.name for x in tmp_path.rglob("*")) == ["a", "curves.png", "postures.png", "tracks.png"]


def test_import_jaxarm_does_not_import_matplotlib():
    code = ("import sys, jaxarm; assert 'matplotlib' not in sys.modules; "
            "jaxarm.plot; assert 'matplotlib' in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True)

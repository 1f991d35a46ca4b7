"""Genome JSON round trip and drawing."""

import dataclasses
import json

import numpy as np
import pytest

from jaxneat.draw import draw, layout
from jaxneat.genome_io import genome_from_dict, genome_to_dict, load_genome, save_genome
from test_neat_crossover import A, B


def test_genome_json_round_trip(tmp_path):
    path = tmp_path / "genome.json"
    genome = dataclasses.replace(A, fitness=3.25)
    save_genome(path, genome)
    data = json.loads(path.read_text())
    assert data["format"] == "jaxneat-genome" and data["version"] == 1 and "activation(" in data["node_semantics"]
    assert data["connections"][0] == {"in": 0, "out": 3, "weight": float(np.float32(0.1)), "enabled": False,
                                      "innovation": 0}
    assert data["nodes"][2]["kind"] == "bias" and data["nodes"][3]["activation"] == "steep_sigmoid"
    loaded = load_genome(path)
    assert loaded == genome
    assert loaded.conn_weight.dtype == np.float32 and loaded.node_id.dtype == np.int32
    assert list(tmp_path.iterdir()) == [path]  # the atomic write left no temporary file


def test_genome_json_rejects_bad_files():
    data = genome_to_dict(B)
    with pytest.raises(ValueError, match="^version:"):
        genome_from_dict({**data, "version": 99})
    with pytest.raises(ValueError, match="^format:"):
        genome_from_dict({**data, "format": "neat-python"})
    cyclic = dict(data, connections=data["connections"] + [
        {"in": 5, "out": 5, "weight": 1.0, "enabled": True, "innovation": 50}])
    with pytest.raises(ValueError, match="cycle"):
        genome_from_dict(cyclic)


def test_layout_puts_inputs_first_hidden_by_depth_outputs_last():
    positions = layout(A)  # 0 -> 4 -> 3 and 1 -> 4: hidden node 4 at depth 1, the output after it
    assert positions[0][0] == positions[1][0] == positions[2][0] == 0
    assert positions[4][0] == 1 and positions[3][0] == 2


def test_draw_writes_a_png(tmp_path):
    path = tmp_path / "net.png"
    draw(A, path)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

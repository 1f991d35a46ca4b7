"""Checkpoints (jaxneat.checkpoint): a run saved and resumed continues bit for bit."""

import numpy as np

from jaxneat import NEAT, load_checkpoint, save_checkpoint
from test_neat_run import assert_same_state, config, evolve


def test_checkpoint_resume_is_bit_exact(tmp_path):
    neat = NEAT(config(target_num_species=4))
    straight = evolve(neat, neat.init(2), 12)
    half = evolve(neat, neat.init(2), 6)
    path = tmp_path / "run.npz"
    save_checkpoint(path, half)
    assert [p.name for p in tmp_path.iterdir()] == ["run.npz"]  # atomic write: no temporary file left
    with np.load(path, allow_pickle=False) as data:  # no object arrays anywhere
        assert all(data[name].dtype != object for name in data.files)
    loaded = load_checkpoint(path)
    assert_same_state(loaded, half)
    assert loaded.config == neat.config
    assert_same_state(evolve(neat, loaded, 6), straight)

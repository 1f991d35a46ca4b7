"""The run state (jaxneat.state): replace_parameters writes new parameters into the chosen genomes only."""

import numpy as np
import pytest

from jaxneat import NEAT, replace_parameters, validate
from test_neat_run import config, evolve


def test_replace_parameters_changes_only_chosen_genomes():
    neat = NEAT(config())
    state = evolve(neat, neat.init(0), 4)
    pop = state.population
    weights = np.full((2, pop.conn_capacity), 0.5, np.float32)
    new = replace_parameters(state, [1, 3], conn_weight=weights)
    assert np.array_equal(new.population.conn_weight[[1, 3]], np.where(pop.conn_valid[[1, 3]], 0.5, 0))
    untouched = np.setdiff1d(np.arange(pop.size), [1, 3])
    assert np.array_equal(new.population.conn_weight[untouched], pop.conn_weight[untouched])
    assert not np.array_equal(state.population.conn_weight[1], new.population.conn_weight[1])  # input kept
    validate(new.population)
    with pytest.raises(ValueError, match="conn_weight: expected shape"):
        replace_parameters(state, [1], conn_weight=weights)
    with pytest.raises(ValueError, match="node_bias: non-finite"):
        replace_parameters(state, [0], node_bias=np.full((1, pop.node_capacity), np.nan))

"""jaxneat.genome: the capacity buckets, the minimal genome, and round trips of the padded layout (one genome
out and back in, re-padding, stacking populations); `validate` on broken layouts."""

import numpy as np
import pytest

from jaxneat.genome import NODE_BIAS, NODE_HIDDEN, NODE_INPUT, NODE_OUTPUT, Population, concatenate, \
    minimal_population, next_pow2, validate
from jaxneat.mutation import add_nodes
from test_neat_mutation import config, start


def test_next_pow2_is_the_smallest_power_of_two_not_below_n():
    for n in range(70):
        bucket = next_pow2(n)
        assert bucket & (bucket - 1) == 0 and bucket >= max(n, 1)
        assert bucket == 1 or bucket // 2 < n


def test_minimal_population_is_every_source_feeding_every_output():
    pop = minimal_population(3, 2, 2, True, 8, 8)
    validate(pop)
    assert pop.node_kind[0, :5].tolist() == [NODE_INPUT, NODE_INPUT, NODE_BIAS, NODE_OUTPUT, NODE_OUTPUT]
    g = pop.genome(1)
    assert sorted(zip(g.conn_in.tolist(), g.conn_out.tolist())) == [(s, o) for s in range(3) for o in (3, 4)]
    assert g.conn_innovation.tolist() == list(range(6)) and g.num_hidden == 0


def grown(size=4, seed=0):
    c = config()
    pop, record = start(size, c, node_capacity=16, conn_capacity=32, seed=seed)
    rng = np.random.default_rng(seed)
    for _ in range(3):
        pop, record = add_nodes(pop, rng.random(size) < 0.7, c, rng, record, {})
    validate(pop)
    assert (pop.node_kind == NODE_HIDDEN).any()  # the round trips below see hidden nodes
    return pop


def test_genomes_out_and_back_in_give_the_same_population():
    pop = grown()
    again = Population.from_genomes([pop.genome(i) for i in range(pop.size)], node_capacity=pop.node_capacity,
                                    conn_capacity=pop.conn_capacity)
    assert all(np.array_equal(a, b) for a, b in zip(again.arrays().values(), pop.arrays().values()))


def test_repadding_and_stacking_keep_every_genome():
    pop, other = grown(3, seed=1), minimal_population(2, 3, 2, True, 8, 8)
    wider = pop.with_capacity(2 * pop.node_capacity, 2 * pop.conn_capacity)
    assert all(wider.genome(i) == pop.genome(i) for i in range(pop.size))
    stacked = concatenate([pop, other])
    assert (stacked.node_capacity, stacked.conn_capacity) == (pop.node_capacity, pop.conn_capacity)
    assert [stacked.genome(i) for i in range(5)] == [pop.genome(i) for i in range(3)] + \
        [other.genome(i) for i in range(2)]
    picked = concatenate([other.take(np.array([1])), pop.take(np.array([0]))])
    assert all(np.array_equal(a, b) for a, b in zip(stacked.take(np.array([4, 0])).arrays().values(),
                                                   picked.arrays().values()))


def test_validate_catches_violations():
    c = config()
    pop, _ = start(2, c)
    bad = pop.copy()
    bad.conn_innovation[1, :2] = bad.conn_innovation[1, 1::-1]
    with pytest.raises(ValueError, match="genome 1: innovation numbers not strictly increasing"):
        validate(bad)
    bad = pop.copy()
    bad.conn_out[0, 0] = 0  # into an input
    with pytest.raises(ValueError, match="genome 0"):
        validate(bad)
    cyclic = Population.from_genomes([pop.genome(0)], node_capacity=8, conn_capacity=16)
    with pytest.raises(ValueError, match="genome 0: the connections contain a cycle"):
        validate(_with_cycle(cyclic))
    # one (in, out) pair with two numbers: across genomes only where numbers are per generation, never twice
    # in one genome
    bad = pop.copy()
    bad.conn_innovation[1, -1] += 50
    validate(bad, one_number_per_pair=False)
    with pytest.raises(ValueError, match="one \\(in, out\\) pair has two innovations"):
        validate(bad)
    bad.conn_in[1, 1], bad.conn_out[1, 1] = bad.conn_in[1, 0], bad.conn_out[1, 0]
    with pytest.raises(ValueError, match="genome 1: two connection genes join the same \\(in, out\\) pair"):
        validate(bad, one_number_per_pair=False)


def _with_cycle(pop):
    """Two hidden nodes feeding each other."""
    pop = pop.copy()
    n = int(pop.node_count[0])
    pop.node_id[0, n:n + 2] = [10, 11]
    pop.node_kind[0, n:n + 2] = NODE_HIDDEN
    pop.node_response[0, n:n + 2] = 1.0
    pop.node_valid[0, n:n + 2] = True
    c = int(pop.conn_count[0])
    pop.conn_in[0, c:c + 2] = [10, 11]
    pop.conn_out[0, c:c + 2] = [11, 10]
    pop.conn_innovation[0, c:c + 2] = [100, 101]
    pop.conn_enabled[0, c:c + 2] = True
    pop.conn_valid[0, c:c + 2] = True
    return pop

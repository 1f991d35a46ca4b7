"""Crossover inheritance rules on hand-made parents."""

import numpy as np

from jaxneat.config import NEATConfig
from jaxneat.crossover import crossover
from jaxneat.genome import NODE_BIAS, NODE_HIDDEN, NODE_INPUT, NODE_OUTPUT, Genome, Population, validate

# Node ids: inputs 0, 1; bias 2; output 3; hidden 4, 5. Innovation -> (in, out):
PAIRS = {0: (0, 3), 1: (1, 3), 2: (2, 3), 3: (0, 4), 4: (4, 3), 5: (1, 4), 6: (1, 5), 7: (5, 3), 8: (4, 5),
         9: (5, 4), 10: (2, 4), 11: (2, 5)}
KINDS = {0: NODE_INPUT, 1: NODE_INPUT, 2: NODE_BIAS, 3: NODE_OUTPUT, 4: NODE_HIDDEN, 5: NODE_HIDDEN}


def genome(genes):
    """genes: {innovation: (weight, enabled)}."""
    innovations = sorted(genes)
    nodes = sorted({0, 1, 2, 3} | {n for i in innovations for n in PAIRS[i]})
    return Genome(
        node_id=np.array(nodes, np.int32), node_kind=np.array([KINDS[n] for n in nodes], np.int8),
        node_activation=np.zeros(len(nodes), np.int8), node_bias=np.zeros(len(nodes), np.float32),
        node_response=np.ones(len(nodes), np.float32),
        conn_in=np.array([PAIRS[i][0] for i in innovations], np.int32),
        conn_out=np.array([PAIRS[i][1] for i in innovations], np.int32),
        conn_weight=np.array([genes[i][0] for i in innovations], np.float32),
        conn_enabled=np.array([genes[i][1] for i in innovations], bool),
        conn_innovation=np.array(innovations, np.int32))


# A (the fitter one) split connection 0 (node 4); B split connection 1 (node 5).
A = genome({0: (0.1, False), 1: (0.2, True), 2: (0.3, True), 3: (1.0, True), 4: (0.1, True), 5: (0.5, True)})
B = genome({0: (-0.1, True), 1: (-0.2, False), 2: (-0.3, True), 6: (1.0, True), 7: (-0.2, True)})
CONFIG = NEATConfig.preset("paper", num_inputs=2, num_outputs=1)


def cross(a, b, n, union, seed=0, config=CONFIG):
    parents = Population.from_genomes([a, b], node_capacity=8, conn_capacity=16)
    children = parents.take(np.zeros(n, np.int64))
    counts = {}
    children = crossover(children, np.arange(n), parents, np.ones(n, np.int64), np.full(n, union), config,
                         np.random.default_rng(seed), counts)
    validate(children)
    return [children.genome(i) for i in range(n)], counts


def test_fitter_parent_gives_the_structure_and_matching_genes_are_random():
    children, _ = cross(A, B, 2000, union=False)
    weights = np.array([c.conn_weight for c in children])
    for c in children:
        assert c.conn_innovation.tolist() == A.conn_innovation.tolist()
        assert c.node_id.tolist() == A.node_id.tolist()
    for slot, innovation in enumerate(A.conn_innovation):
        w = weights[:, slot]
        if innovation in B.conn_innovation:  # matching: from either parent, about half each
            b_weight = B.conn_weight[B.conn_innovation == innovation][0]
            assert set(np.unique(w)) == {A.conn_weight[slot], b_weight}
            assert abs(np.mean(w == b_weight) - 0.5) < 0.05
        else:  # disjoint genes come from the fitter parent
            assert np.all(w == A.conn_weight[slot])


def test_gene_disabled_in_either_parent_is_disabled_with_probability_075():
    children, _ = cross(A, B, 4000, union=False)
    enabled = np.array([c.conn_enabled for c in children])
    disabled_rate = 1 - enabled.mean(axis=0)
    # innovation 0: disabled in A; 1: disabled in B; 2: enabled in both; 3-5: A only, enabled.
    assert abs(disabled_rate[0] - 0.75) < 0.03 and abs(disabled_rate[1] - 0.75) < 0.03
    assert np.all(disabled_rate[2:] == 0)


def test_neat_pythons_rule_for_the_enabled_flag_touches_matching_genes_only():
    # the fitter C against D. Matching: 0 disabled in C only, 1 disabled in both, 2 enabled in both;
    # C's own genes: 3 disabled, 4 enabled
    c = genome({0: (0.1, False), 1: (0.2, False), 2: (0.3, True), 3: (1.0, False), 4: (0.1, True)})
    d = genome({0: (-0.1, True), 1: (-0.2, False), 2: (-0.3, True)})
    n = 4000
    # neat-python's DefaultConnectionGene.crossover: the flag of either parent (1/2 each), then disabled with
    # 0.75 if either parent's is; copied genes keep theirs
    neat_python = {0: 0.5 * 0.25, 1: 0.0, 2: 1.0, 3: 0.0, 4: 1.0}
    paper = {0: 0.25, 1: 0.25, 2: 1.0, 3: 0.25, 4: 1.0}  # disabled in either parent: enabled with 0.25
    for rule, expected in (("neat-python", neat_python), ("paper", paper)):
        children, _ = cross(c, d, n, union=False, config=CONFIG.replace(crossover_enabled_rule=rule))
        enabled = np.array([child.conn_enabled for child in children]).mean(axis=0)
        for slot, p in expected.items():
            assert abs(enabled[slot] - p) < 5 * np.sqrt(p * (1 - p) / n) + 1e-12, (rule, slot, enabled[slot])


def test_equal_fitness_inherits_disjoint_and_excess_genes_of_both():
    children, counts = cross(A, B, 200, union=True)
    assert counts.get("crossover_cycles", 0) == 0
    for c in children:
        assert c.conn_innovation.tolist() == [0, 1, 2, 3, 4, 5, 6, 7]
        assert c.node_id.tolist() == [0, 1, 2, 3, 4, 5]
        for innovation in (6, 7):  # B's excess genes keep B's weights
            assert c.conn_weight[c.conn_innovation == innovation][0] == B.conn_weight[B.conn_innovation ==
                                                                                    innovation][0]


def test_union_that_would_close_a_cycle_keeps_the_fitter_structure():
    a = genome({0: (1.0, True), 3: (1.0, True), 4: (1.0, True), 6: (1.0, True), 7: (1.0, True), 8: (1.0, True)})
    b = genome({0: (1.0, True), 3: (1.0, True), 4: (1.0, True), 6: (1.0, True), 7: (1.0, True), 9: (1.0, True),
                10: (1.0, True)})  # 4 -> 5 in a, 5 -> 4 in b
    children, counts = cross(a, b, 50, union=True)
    assert counts["crossover_cycles"] == 50
    assert all(c.conn_innovation.tolist() == a.conn_innovation.tolist() for c in children)


def test_union_without_cycle_grows_capacity_when_needed():
    a = genome({0: (1.0, True), 1: (1.0, True), 2: (1.0, True), 3: (1.0, True), 4: (1.0, True), 5: (1.0, True),
                10: (1.0, True), 8: (1.0, True)})
    b = genome({0: (1.0, True), 6: (1.0, True), 7: (1.0, True), 11: (1.0, True)})
    parents = Population.from_genomes([a, b], node_capacity=8, conn_capacity=8)
    children = parents.take(np.zeros(3, np.int64))
    counts = {}
    children = crossover(children, np.arange(3), parents, np.ones(3, np.int64), np.array([True, False, True]),
                         CONFIG, np.random.default_rng(0), counts)
    assert children.conn_capacity == 16 and counts["grown_conns"] == 1
    assert children.conn_count.tolist() == [11, 8, 11]
    validate(children)

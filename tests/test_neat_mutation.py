"""Mutations: invariants after thousands of random mutations, add-node and add-connection semantics, capacity
growth and refusal, structural mutation modes (historical markings: test_innovation.py)."""

import dataclasses

import numpy as np

from jaxneat.config import NEATConfig
from jaxneat.genome import NODE_HIDDEN, minimal_population, validate
from jaxneat.innovation import InnovationRecord
from jaxneat.mutation import add_connections, add_nodes, mutate


def config(**overrides):
    return NEATConfig.preset("paper", num_inputs=3, num_outputs=2, **overrides)


def start(size, c, node_capacity=8, conn_capacity=8, seed=0):
    pop = minimal_population(size, c.num_inputs, c.num_outputs, c.bias_node, node_capacity, conn_capacity)
    pop.conn_weight[pop.conn_valid] = np.random.default_rng(seed).normal(size=int(pop.conn_valid.sum()))
    return pop, InnovationRecord.from_population(pop, next_node_id=c.num_fixed_nodes)


def python_has_cycle(genome):
    """Independent check: depth-first search over all connection genes of one genome."""
    edges = {}
    for a, b in zip(genome.conn_in.tolist(), genome.conn_out.tolist()):
        edges.setdefault(a, []).append(b)
    state = {}

    def visit(n):
        state[n] = 1
        for m in edges.get(n, []):
            if state.get(m) == 1 or (m not in state and visit(m)):
                return True
        state[n] = 2
        return False

    return any(n not in state and visit(n) for n in list(edges))


def assert_one_record_number_per_pair(pop, record):
    """Every gene's innovation is the record's one number for its (in, out) pair."""
    valid = pop.conn_valid
    keys = (pop.conn_in[valid].astype(np.int64) << 32) | pop.conn_out[valid]
    pos = np.searchsorted(record.pair_keys, keys)
    assert np.array_equal(record.pair_keys[pos], keys)
    assert np.array_equal(record.pair_innovations[pos], pop.conn_innovation[valid])


def test_invariants_after_thousands_of_random_mutations():
    c = config(node_add_prob=0.4, conn_add_prob=0.6, enabled_mutate_rate=0.05, weight_mutate_genome_prob=1.0)
    pop, record = start(40, c)
    rng = np.random.default_rng(1)
    counts = {}
    for _ in range(100):
        pop, record = mutate(pop, np.ones(pop.size, bool), c, rng, record, counts)
        validate(pop)
    assert counts["node_added"] > 1000 and counts["conn_added"] > 1000
    assert counts.get("grown_nodes", 0) >= 1 and counts.get("grown_conns", 0) >= 1
    for i in range(pop.size):
        assert not python_has_cycle(pop.genome(i))
    # Every gene's innovation is the record's number for its (in, out) pair; ids below the counters.
    assert_one_record_number_per_pair(pop, record)
    assert pop.conn_innovation[pop.conn_valid].max() < record.next_innovation
    assert pop.node_id[pop.node_valid].max() < record.next_node_id
    # Every node split of the record's connections created the recorded node (or a fresh re-split id).
    assert np.all(np.diff(record.split_innovations) > 0)


def test_activation_mutation_keeps_a_fixed_output_activation():
    from jaxneat.activations import activation_index
    from jaxneat.neat import NEAT

    c = config(activation_default="tanh", activation_options=("tanh", "relu", "sin"), activation_mutate_rate=0.5,
               output_activation="identity", node_add_prob=0.5, pop_size=40)
    neat = NEAT(c)
    state = neat.init(0)
    for _ in range(10):
        state, _ = neat.tell(state, np.random.default_rng(0).random(40))
    pop = state.population
    outputs = pop.node_valid & (pop.node_kind == 3)
    hidden = pop.node_valid & (pop.node_kind == NODE_HIDDEN)
    assert np.all(pop.node_activation[outputs] == activation_index("identity"))
    used = set(pop.node_activation[hidden].tolist())
    assert used == {activation_index(a) for a in ("tanh", "relu", "sin")}


def test_add_node_splits_a_connection():
    c = config()
    pop, record = start(3, c)
    before = pop.copy()
    pop, record = add_nodes(pop, np.ones(3, bool), c, np.random.default_rng(0), record, {})
    validate(pop)
    new_ids = set()
    for i in range(3):
        g, old = pop.genome(i), before.genome(i)
        hidden = g.node_id[g.node_kind == NODE_HIDDEN]
        assert hidden.size == 1
        n = hidden[0]
        new_ids.add(int(n))
        into, out_of = np.flatnonzero(g.conn_out == n), np.flatnonzero(g.conn_in == n)
        assert into.size == 1 and out_of.size == 1
        a, b = g.conn_in[into[0]], g.conn_out[out_of[0]]
        split = np.flatnonzero((old.conn_in == a) & (old.conn_out == b))[0]
        after = np.flatnonzero((g.conn_in == a) & (g.conn_out == b))[0]
        assert old.conn_enabled[split] and not g.conn_enabled[after]
        assert g.conn_weight[into[0]] == 1.0 and g.conn_weight[out_of[0]] == old.conn_weight[split]
        assert g.conn_enabled[into[0]] and g.conn_enabled[out_of[0]]


def test_connections_from_the_bias_node_are_not_split_when_configured():
    c = config(node_add_split_bias=False)  # bias node id 3
    pop, record = start(200, c)
    pop, record = add_nodes(pop, np.ones(200, bool), c, np.random.default_rng(0), record, {})
    split = pop.conn_valid & ~pop.conn_enabled
    assert split.sum() == 200 and not np.any(split & (pop.conn_in == 3))
    only_bias = start(1, c)[0]
    only_bias.conn_enabled[0, only_bias.conn_in[0] != 3] = False
    only_bias, _ = add_nodes(only_bias, np.ones(1, bool), c, np.random.default_rng(0), record, {})
    assert only_bias.hidden_count()[0] == 1
    anywhere = config(node_add_split_bias=True)
    pop, record = start(200, anywhere)
    pop, _ = add_nodes(pop, np.ones(200, bool), anywhere, np.random.default_rng(0), record, {})
    assert np.any(pop.conn_valid & ~pop.conn_enabled & (pop.conn_in == 3))  # any enabled connection


def test_resplitting_a_reenabled_connection_gets_a_fresh_node():
    c = config()
    pop, record = start(1, c)
    pop.conn_enabled[:, 1:] = False
    pop, record = add_nodes(pop, np.ones(1, bool), c, np.random.default_rng(0), record, {})
    pop.conn_enabled[0, 0] = True  # re-enable the split connection (innovation 0), disable the rest
    pop.conn_enabled[0, 1:] = False
    pop, record = add_nodes(pop, np.ones(1, bool), c, np.random.default_rng(0), record, {})
    validate(pop)
    assert np.sum(pop.node_valid[0] & (pop.node_kind[0] == NODE_HIDDEN)) == 2


def test_add_connection_only_new_acyclic_pairs_and_counts_full_genomes():
    c = config()
    pop, record = start(1, c, node_capacity=8, conn_capacity=32)
    counts = {}
    rng = np.random.default_rng(0)
    for _ in range(8):  # split a few connections to get hidden nodes
        pop, record = add_nodes(pop, np.ones(1, bool), c, rng, record, counts)
    added = 0
    while counts.get("conn_add_no_pair", 0) == 0:
        pop, record = add_connections(pop, np.ones(1, bool), c, rng, record, counts)
        validate(pop)
        added += 1
        assert added < 200
    g = pop.genome(0)
    assert not python_has_cycle(g)
    # Saturated: every remaining pair either exists, closes a cycle or ends in an input/bias node.
    ids = g.node_id.tolist()
    targets = [n for n, k in zip(ids, g.node_kind) if k >= NODE_HIDDEN]
    existing = set(zip(g.conn_in.tolist(), g.conn_out.tolist()))
    for u in ids:
        for v in targets:
            if u != v and (u, v) not in existing:
                probe = dataclasses.replace(g, conn_in=np.append(g.conn_in, u), conn_out=np.append(g.conn_out, v))
                assert python_has_cycle(probe)


def test_capacity_grows_to_the_next_power_of_two():
    c = config()
    pop, record = start(4, c, node_capacity=6, conn_capacity=8)  # 8 of 8 connection slots used
    counts = {}
    pop, record = add_nodes(pop, np.array([True, False, False, False]), c, np.random.default_rng(0), record,
                            counts)
    assert (pop.node_capacity, pop.conn_capacity) == (8, 16)
    assert counts["grown_nodes"] == 1 and counts["grown_conns"] == 1 and counts["node_added"] == 1
    validate(pop)


def test_capacity_limit_refuses_and_counts():
    c = config(max_node_capacity=6, max_conn_capacity=8)
    pop, record = start(2, c, node_capacity=6, conn_capacity=8)
    counts = {}
    before = pop.copy()
    pop, record = add_nodes(pop, np.ones(2, bool), c, np.random.default_rng(0), record, counts)
    assert counts["refused"] == 2 and counts.get("node_added", 0) == 0
    assert (pop.node_capacity, pop.conn_capacity) == (6, 8)
    assert all(np.array_equal(a, b) for a, b in zip(pop.arrays().values(), before.arrays().values()))


def _offspring_changes(before, after):
    """Per genome: (new node genes, new connection genes, whether any inherited weight changed)."""
    nodes = after.node_valid.sum(axis=1) - before.node_valid.sum(axis=1)
    conns = after.conn_valid.sum(axis=1) - before.conn_valid.sum(axis=1)
    changed = np.zeros(before.size, bool)
    for i in range(before.size):
        old, new = before.genome(i), after.genome(i)
        weight = dict(zip(new.conn_innovation.tolist(), new.conn_weight.tolist()))
        changed[i] = any(weight[k] != w for k, w in zip(old.conn_innovation.tolist(), old.conn_weight.tolist()))
    return nodes, conns, changed


def _grown_population(c, size, seed):
    """Genomes with a few hidden nodes, so that both add-node and add-connection have room to act."""
    pop, record = start(size, c, node_capacity=16, conn_capacity=32, seed=seed)
    rng = np.random.default_rng(seed)
    for _ in range(3):
        pop, record = add_nodes(pop, np.ones(size, bool), c, rng, record, {})
    return pop, record, rng


def test_exclusive_structural_mutation_as_in_the_reference_code():
    """single_structural_mutation + mutate_attributes_with_structure = false: over thousands of offspring none
    gets both a new node and a new connection, none with a structural mutation has a weight perturbed, and
    the two kinds occur at their configured rates."""
    c = config(node_add_prob=0.3, conn_add_prob=0.4, weight_mutate_genome_prob=1.0, weight_mutate_rate=1.0,
               weight_replace_rate=0.0, single_structural_mutation=True, mutate_attributes_with_structure=False)
    pop, record, rng = _grown_population(c, 3000, seed=2)
    before = pop.copy()
    counts = {}
    pop, record = mutate(pop, np.ones(pop.size, bool), c, rng, record, counts)
    validate(pop)
    nodes, conns, changed = _offspring_changes(before, pop)
    got_node, got_conn = nodes == 1, (nodes == 0) & (conns == 1)
    assert not np.any((nodes == 1) & (conns != 2)), "an offspring with a new node also got a new connection"
    assert not np.any(changed & (got_node | got_conn)), "a structurally mutated offspring had weights perturbed"
    # Every other offspring had its weights perturbed, except those drawn for add connection without a free pair.
    assert np.sum(~changed & ~(got_node | got_conn)) == counts.get("conn_add_no_pair", 0)
    # Binomial rates over 3000 offspring: standard deviations 0.0084 and 0.0089; 5 sigma bounds.
    assert abs(got_node.mean() - 0.3) < 0.042
    assert abs(got_conn.mean() - 0.4) < 0.045


def test_independent_structural_mutations_by_default():
    """The default (neat-python) draws add node and add connection independently and mutates the weights of
    every offspring, structural or not: the check above fails on it."""
    c = config(node_add_prob=0.3, conn_add_prob=0.4, weight_mutate_genome_prob=1.0, weight_mutate_rate=1.0,
               weight_replace_rate=0.0)
    pop, record, rng = _grown_population(c, 3000, seed=3)
    before = pop.copy()
    pop, record = mutate(pop, np.ones(pop.size, bool), c, rng, record, {})
    nodes, conns, changed = _offspring_changes(before, pop)
    both = (nodes == 1) & (conns == 3)
    assert abs(both.mean() - 0.3 * 0.4) < 0.03  # 5 sigma of a binomial rate 0.12 over 3000
    assert np.all(changed)


def test_single_structural_mutation_scales_probabilities_that_sum_above_one():
    from jaxneat.mutation import structural_choices

    c = config(node_add_prob=0.9, conn_add_prob=0.6, single_structural_mutation=True)
    node, conn = structural_choices(c, np.random.default_rng(0), 20000)[:2]
    assert not np.any(node & conn)
    # 0.9 / 1.5 and 0.6 / 1.5; 5 sigma of binomial rates over 20000 draws: 0.017.
    assert abs(node.mean() - 0.6) < 0.017 and abs(conn.mean() - 0.4) < 0.017


def test_random_pair_connections_as_in_neat_python():
    """conn_add_pair = "random": one drawn pair per offspring (a source among the inputs, bias node and hidden
    nodes, a target among the hidden and output nodes), added only when new and acyclic. After one split a->h->b
    a genome has 5 sources and 3 targets, and 4 of the 15 pairs are admissible (the 3 other sources -> h, h ->
    the other output), so that is the rate of success; a full minimal genome admits none."""
    c = config(conn_add_pair="random")
    pop, record = start(3000, c, node_capacity=16, conn_capacity=32, seed=4)
    counts = {}
    full, _ = add_connections(pop.copy(), np.ones(pop.size, bool), c, np.random.default_rng(0), record, counts)
    assert counts["conn_add_rejected"] == pop.size and full.conn_count.max() == pop.conn_count.max()
    rng = np.random.default_rng(5)
    pop, record = add_nodes(pop, np.ones(pop.size, bool), c, rng, record, {})
    before = pop.copy()
    counts = {}
    pop, record = add_connections(pop, np.ones(pop.size, bool), c, rng, record, counts)
    validate(pop)
    added = pop.conn_count - before.conn_count
    assert set(added.tolist()) <= {0, 1} and counts["conn_add_rejected"] == np.sum(added == 0)
    assert abs(added.mean() - 4 / 15) < 0.041  # 5 sigma of a binomial rate over 3000 genomes
    for i in np.flatnonzero(added)[:200]:
        g, old = pop.genome(i), before.genome(i)
        new = set(zip(g.conn_in.tolist(), g.conn_out.tolist())) - set(zip(old.conn_in.tolist(), old.conn_out.tolist()))
        (source, _), = new
        assert g.node_kind[list(g.node_id).index(source)] != 3  # never from an output


def split_genes(before, after):
    """(P,) slot in ``before`` of the connection that ``after`` split (one new node per genome)."""
    slots = []
    for i in range(after.size):
        node = after.node_id[i][after.node_valid[i] & (after.node_kind[i] == NODE_HIDDEN)][0]
        a = after.conn_in[i][after.conn_valid[i] & (after.conn_out[i] == node)][0]
        b = after.conn_out[i][after.conn_valid[i] & (after.conn_in[i] == node)][0]
        slots.append(np.flatnonzero(before.conn_valid[i] & (before.conn_in[i] == a) & (before.conn_out[i] == b))[0])
    return np.array(slots)


def test_disabled_connections_are_split_when_configured_and_new_nodes_may_start_at_zero_bias():
    # minimal genomes (3 inputs, bias node, 2 outputs: 8 connections), 6 of the 8 disabled
    c = config(node_add_split_disabled=True, node_add_zero_bias=True, node_add_split_bias=True, bias_init_stdev=1.0)
    pop, record = start(2000, c, node_capacity=16, conn_capacity=16)
    pop.conn_enabled[:, 2:] = False
    before = pop.copy()
    pop, record = add_nodes(pop, np.ones(pop.size, bool), c, np.random.default_rng(0), record, {})
    validate(pop)
    new_node = pop.node_valid & (pop.node_kind == NODE_HIDDEN)
    assert new_node.sum() == pop.size and np.all(pop.node_bias[new_node] == 0.0)
    split = split_genes(before, pop)
    disabled = ~before.conn_enabled[np.arange(pop.size), split]
    assert abs(disabled.mean() - 6 / 8) < 5 * np.sqrt(6 / 8 * 2 / 8 / pop.size)  # uniform over the 8 genes
    # by default only enabled genes are split, and a new node draws its bias from the initial distribution
    default = config(node_add_split_bias=True, bias_init_stdev=1.0)
    pop, record = start(200, default, node_capacity=16, conn_capacity=16)
    pop.conn_enabled[:, 2:] = False
    before = pop.copy()
    pop, _ = add_nodes(pop, np.ones(pop.size, bool), default, np.random.default_rng(0), record, {})
    assert np.all(split_genes(before, pop) < 2)
    assert np.all(pop.node_bias[pop.node_valid & (pop.node_kind == NODE_HIDDEN)] != 0.0)


def test_neat_python_mutation_order_mutates_the_new_genes_too():
    # every weight perturbed: the genes a node split adds (weight 1 and the old weight) change only when the
    # attribute mutations come after the structural ones
    rates = dict(node_add_prob=1.0, conn_add_prob=0.0, weight_mutate_genome_prob=1.0, weight_mutate_rate=1.0,
                 weight_replace_rate=0.0)
    for order, perturbed in (("attributes_first", False), ("neat-python", True)):
        c = config(mutation_order=order, **rates)
        pop, record = start(50, c)
        pop, _ = mutate(pop, np.ones(pop.size, bool), c, np.random.default_rng(0), record, {})
        validate(pop)
        hidden = pop.node_id[pop.node_kind == NODE_HIDDEN].reshape(pop.size, 1)
        into_new = pop.conn_valid & (pop.conn_out == hidden)
        assert into_new.sum() == pop.size
        assert np.all(pop.conn_weight[into_new] != 1.0) == perturbed
        assert np.all(pop.conn_weight[into_new] == 1.0) == (not perturbed)


def test_new_node_ids_name_one_split_for_the_run_or_every_mutation_with_node_add_new_ids():
    # 300 minimal genomes (8 connections each) split one connection each, twice: many genomes split the
    # same connection, in the same call and in the next one
    for new_ids in (False, True):
        c = config(node_add_new_ids=new_ids, node_add_split_bias=True)
        pop, record = start(300, c, node_capacity=16, conn_capacity=16)
        rng = np.random.default_rng(3)
        split_of = {}  # every new node id -> the (in, out) pairs whose split gave it
        for _ in range(2):
            held = [set(pop.genome(i).node_id.tolist()) for i in range(pop.size)]
            pop, record = add_nodes(pop, np.ones(pop.size, bool), c, rng, record, {})
            validate(pop)
            for i in range(pop.size):
                g = pop.genome(i)
                node, = [n for n in g.node_id[g.node_kind == NODE_HIDDEN].tolist() if n not in held[i]]
                pair = (int(g.conn_in[g.conn_out == node][0]), int(g.conn_out[g.conn_in == node][0]))
                split_of.setdefault(node, set()).add(pair)
        pairs = set().union(*split_of.values())
        if new_ids:  # a node of its own for each of the 600 mutations
            assert len(split_of) == 2 * pop.size
        else:  # one node per split pair, shared by the genomes that split it (each genome splits a pair
            # once: the split disables it)
            assert all(len(p) == 1 for p in split_of.values()) and len(split_of) == len(pairs) < pop.size
        assert_one_record_number_per_pair(pop, record)

"""Deletion mutations (jaxneat.deletion): invariants over thousands of random additions and deletions, each
deletion against a plain-Python one on the genome's gene lists, the draws uniform, the rates of the
structural modes, and configs without deletions unchanged."""

import numpy as np

from jaxneat.config import NEATConfig
from jaxneat.deletion import delete_connections, delete_nodes
from jaxneat.genome import NODE_HIDDEN, minimal_population, validate
from jaxneat.innovation import InnovationRecord
from jaxneat.mutation import add_nodes, mutate, structural_choices
from jaxneat.neat import NEAT
from jaxneat.network import compile_networks, forward_population
from jaxneat.species import SpeciesSet, speciate

from test_neat_mutation import python_has_cycle


def config(**overrides):
    return NEATConfig.preset("paper", num_inputs=3, num_outputs=2, **overrides)


def grown(c, size, seed, splits=4):
    """Genomes with hidden nodes (several splits each), weights random."""
    pop = minimal_population(size, c.num_inputs, c.num_outputs, c.bias_node, 16, 32)
    rng = np.random.default_rng(seed)
    pop.conn_weight[pop.conn_valid] = rng.normal(size=int(pop.conn_valid.sum()))
    record = InnovationRecord.from_population(pop, next_node_id=c.num_fixed_nodes)
    for _ in range(splits):
        pop, record = add_nodes(pop, np.ones(size, bool), c, rng, record, {})
    return pop, record, rng


def gene_lists(pop, i):
    """(nodes, connections) of genome i as plain Python: {id: (kind, activation, bias, response)} and
    {innovation: (in, out, weight, enabled)}."""
    g = pop.genome(i)
    nodes = {int(n): (int(k), int(a), float(b), float(r))
             for n, k, a, b, r in zip(g.node_id, g.node_kind, g.node_activation, g.node_bias, g.node_response)}
    conns = {int(k): (int(a), int(b), float(w), bool(e))
             for k, a, b, w, e in zip(g.conn_innovation, g.conn_in, g.conn_out, g.conn_weight, g.conn_enabled)}
    return nodes, conns


def test_invariants_after_thousands_of_random_additions_and_deletions():
    c = config(node_add_prob=0.4, conn_add_prob=0.6, node_delete_prob=0.3, conn_delete_prob=0.5,
               enabled_mutate_rate=0.05)
    pop, record, rng = grown(c, 40, seed=1, splits=1)
    counts = {}
    for _ in range(100):
        pop, record = mutate(pop, np.ones(pop.size, bool), c, rng, record, counts)
        validate(pop)  # valid prefixes, sorted genes, zeroed empty slots, no dangling connection, no cycle
    assert counts["node_deleted"] > 500 and counts["conn_deleted"] > 1000
    assert counts["node_added"] > 1000 and counts["conn_added"] > 1000
    for i in range(pop.size):
        assert not python_has_cycle(pop.genome(i))


def test_delete_node_removes_one_hidden_node_and_exactly_its_connections():
    c = config()
    pop, _, rng = grown(c, 300, seed=2)
    pop.conn_enabled[:, ::3] = False  # disabled genes go too
    before = pop.copy()
    counts = {}
    pop = delete_nodes(pop, np.ones(pop.size, bool), c, rng, counts)
    validate(pop)
    assert counts["node_deleted"] == pop.size
    chosen = []
    for i in range(pop.size):
        old_nodes, old_conns = gene_lists(before, i)
        nodes, conns = gene_lists(pop, i)
        gone = set(old_nodes) - set(nodes)
        assert len(gone) == 1 and set(nodes) < set(old_nodes)
        node = gone.pop()
        assert old_nodes[node][0] == NODE_HIDDEN
        assert all(nodes[n] == old_nodes[n] for n in nodes)
        assert conns == {k: v for k, v in old_conns.items() if node not in v[:2]}
        chosen.append(sorted(n for n, v in old_nodes.items() if v[0] == NODE_HIDDEN).index(node))
    # uniform over the 4 hidden nodes every genome has: 300 draws, each rank expected 75 times
    assert np.bincount(chosen, minlength=4).min() > 40
    # genomes without hidden nodes keep every gene
    minimal = minimal_population(5, c.num_inputs, c.num_outputs, c.bias_node, 8, 8)
    same = delete_nodes(minimal.copy(), np.ones(5, bool), c, rng, counts)
    assert all(np.array_equal(a, b) for a, b in zip(same.arrays().values(), minimal.arrays().values()))


def test_delete_connection_removes_one_gene_and_leaves_the_nodes():
    c = config()
    pop, _, rng = grown(c, 300, seed=3)
    before = pop.copy()
    selected = np.arange(pop.size) % 3 != 0
    counts = {}
    pop = delete_connections(pop, selected, rng, counts)
    validate(pop)
    assert counts["conn_deleted"] == selected.sum()
    positions = []
    for i in range(pop.size):
        old_nodes, old_conns = gene_lists(before, i)
        nodes, conns = gene_lists(pop, i)
        assert nodes == old_nodes
        gone = set(old_conns) - set(conns)
        assert len(gone) == int(selected[i]) and all(conns[k] == old_conns[k] for k in conns)
        if gone:
            positions.append(sorted(old_conns).index(gone.pop()))
    # uniform over the 14 genes (6 initial + 2 per split) of every genome: 200 draws, expected 14.3 each
    assert len(set(before.conn_count)) == 1 and np.bincount(positions, minlength=14).min() > 2


def test_single_structural_mutation_picks_one_of_four_in_neat_pythons_order():
    c = config(node_add_prob=0.2, node_delete_prob=0.3, conn_add_prob=0.4, conn_delete_prob=0.6,
               single_structural_mutation=True)
    choice = structural_choices(c, np.random.default_rng(0), 20000)
    assert np.stack(choice).sum(axis=0).max() == 1
    # each probability over their sum 1.5; 5 sigma of a binomial rate over 20000 draws: at most 0.0175
    for mask, p in zip((choice.add_node, choice.delete_node, choice.add_conn, choice.delete_conn), (0.2, 0.3, 0.4, 0.6)):
        assert abs(mask.mean() - p / 1.5) < 0.0175
    u = np.random.default_rng(0).random(20000) * 1.5  # neat-python's order: one draw against the running sums
    assert np.array_equal(choice.delete_node, (u >= 0.2) & (u < 0.5))
    assert np.array_equal(choice.delete_conn, (u >= 0.9) & (u < 1.5))
    independent = structural_choices(config(node_delete_prob=0.3, conn_delete_prob=0.6), np.random.default_rng(0),
                                     20000)
    assert abs(independent.delete_node.mean() - 0.3) < 0.017 and abs(independent.delete_conn.mean() - 0.6) < 0.017
    assert abs((independent.delete_node & independent.delete_conn).mean() - 0.18) < 0.014


def test_without_deletions_a_run_is_the_run_before_they_existed():
    """Deletions off (probability 0) draw no random numbers: the random stream, and so every generation, is
    the one the mutation code gave before deletions existed (pinned by the first draws of the structural
    choice, which were the two masks alone)."""
    c = config(pop_size=30)
    rng, old = np.random.default_rng(5), np.random.default_rng(5)
    choice = structural_choices(c, rng, 30)
    assert np.array_equal(choice.add_node, old.random(30) < c.node_add_prob)
    assert np.array_equal(choice.add_conn, old.random(30) < c.conn_add_prob)
    assert not choice.delete_node.any() and not choice.delete_conn.any()
    assert rng.random() == old.random()  # no draw left behind
    single = config(pop_size=30, single_structural_mutation=True, node_add_prob=0.3, conn_add_prob=0.5)
    rng, old = np.random.default_rng(6), np.random.default_rng(6)
    choice = structural_choices(single, rng, 30)
    u = old.random(30)
    assert np.array_equal(choice.add_node, u < 0.3) and np.array_equal(choice.add_conn, (u >= 0.3) & (u < 0.8))
    assert rng.random() == old.random()


def test_the_neat_python_preset_deletes_and_counts_in_info():
    c = NEATConfig.preset("neat-python", num_inputs=2, num_outputs=1, pop_size=50)
    assert (c.node_delete_prob, c.conn_delete_prob) == (0.2, 0.5)
    neat = NEAT(c)
    state = neat.init(0)
    deleted = {"nodes_deleted": 0, "conns_deleted": 0}
    for _ in range(8):
        state, info = neat.tell(state, np.random.default_rng(state.generation).random(50))
        for key in deleted:
            deleted[key] += info[key]
    validate(state.population, one_number_per_pair=False)  # the preset numbers genes per generation
    assert deleted["nodes_deleted"] > 0 and deleted["conns_deleted"] > 50


def test_genomes_left_without_connections_speciate_and_evaluate():
    c = config(bias_init_stdev=1.0)
    pop, _, rng = grown(c, 12, seed=4, splits=0)
    pop.node_bias[pop.node_valid & (pop.node_kind == 3)] = rng.normal(size=12 * c.num_outputs)
    for _ in range((c.num_inputs + 1) * c.num_outputs):
        pop = delete_connections(pop, np.ones(12, bool), rng, {})
    assert pop.conn_count.max() == 0
    validate(pop)
    member, species = speciate(pop, SpeciesSet.empty(pop), c.compatibility_threshold, c, rng, 0)
    assert species.count == 1 and np.all(member == 0)  # no genes: distance 0 to each other
    again, _ = speciate(pop, species, c.compatibility_threshold, c, rng, 1)
    assert np.all(again == 0)
    out = np.asarray(forward_population(compile_networks(pop), np.zeros((2, c.num_inputs), np.float32)))
    bias = pop.node_bias[:, c.num_inputs + 1:c.num_fixed_nodes]
    np.testing.assert_allclose(out, np.broadcast_to((1 / (1 + np.exp(-4.9 * bias)))[:, None, :], out.shape),
                               rtol=1e-6, atol=1e-7)  # steep_sigmoid of the bias alone

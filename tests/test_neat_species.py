"""Compatibility distance, speciation, species champions and representatives, crossover of equal parents
(reproduction and stagnation: test_reproduction.py, test_stagnation.py)."""

import numpy as np
import pytest

from jaxneat.config import NEATConfig
from jaxneat.genome import Population, minimal_population, validate
from jaxneat.innovation import InnovationRecord
from jaxneat.neat import NEAT
from jaxneat.reproduction import Fitness, reproduce
from jaxneat.species import _BOUND_SLOTS, SpeciesSet, _genes, _Reference, compatibility, speciate
from test_neat_crossover import A, B
from test_innovation import some_pair_holds_several_numbers

CONFIG = NEATConfig.preset("paper", num_inputs=2, num_outputs=1)


def brute_distance(g, h, c):
    """Plain-Python compatibility distance of the paper."""
    a = dict(zip(g.conn_innovation.tolist(), g.conn_weight.tolist()))
    b = dict(zip(h.conn_innovation.tolist(), h.conn_weight.tolist()))
    last_a, last_b = max(a, default=-1), max(b, default=-1)
    matching = set(a) & set(b)
    excess = sum(i > last_b for i in a if i not in b) + sum(i > last_a for i in b if i not in a)
    disjoint = len(a) + len(b) - 2 * len(matching) - excess
    n = max(len(a), len(b))
    n = 1 if n < c.compatibility_normalize_min_genes else n
    w = np.mean([abs(a[i] - b[i]) for i in matching]) if matching else 0.0
    return (c.compatibility_excess_coefficient * excess + c.compatibility_disjoint_coefficient * disjoint) / n \
        + c.compatibility_weight_coefficient * w


def test_distance_matches_a_hand_computation():
    c = CONFIG.replace(compatibility_excess_coefficient=1.3, compatibility_disjoint_coefficient=0.7)
    pop = Population.from_genomes([A, B])
    # E = 2 (B's 6, 7 beyond A's last innovation 5), D = 3 (A's 3, 4, 5), W = mean |0.2|, |0.4|, |0.6| = 0.4.
    expected = 1.3 * 2 + 0.7 * 3 + 0.4 * 0.4
    d = compatibility(pop, pop, c)
    assert d[0, 1] == pytest.approx(expected) and d[1, 0] == pytest.approx(expected)
    assert d[0, 0] == 0 and d[1, 1] == 0
    normalised = compatibility(pop, pop, c.replace(compatibility_normalize_min_genes=0))
    assert normalised[0, 1] == pytest.approx((1.3 * 2 + 0.7 * 3) / 6 + 0.4 * 0.4)


def evolved(c, seed, generations):
    """The population after ``generations`` generations of random fitness."""
    neat = NEAT(c)
    state = neat.init(seed)
    rng = np.random.default_rng(seed)
    for _ in range(generations):
        state, _ = neat.tell(state, rng.random(c.pop_size))
    return state.population


def test_distance_symmetric_and_matches_reference_on_evolved_genomes():
    c = CONFIG.replace(pop_size=40, node_add_prob=0.3, conn_add_prob=0.4, compatibility_normalize_min_genes=12)
    pop = evolved(c, 3, 12)
    d = compatibility(pop, pop, c)
    assert np.allclose(d, d.T, atol=1e-12) and np.all(np.diag(d) == 0)
    some = range(0, 40, 3)
    reference = np.array([[brute_distance(pop.genome(i), pop.genome(j), c) for j in some] for i in some])
    assert np.allclose(d[np.ix_(some, some)], reference, atol=1e-6)


@pytest.mark.parametrize("normalize_min_genes", [0, 20])
def test_distance_of_genomes_with_hundreds_of_genes_matches_reference(normalize_min_genes):
    # Over 255 genes a genome: the counts of matching genes no longer fit a byte.
    c = NEATConfig.preset("paper", num_inputs=18, num_outputs=15, pop_size=12, node_add_prob=0.5,
                          conn_add_prob=0.5, compatibility_normalize_min_genes=normalize_min_genes)
    pop = evolved(c, 1, 4)
    assert pop.conn_valid.sum(axis=1).min() > 255
    d = compatibility(pop, pop, c)
    reference = np.array([[brute_distance(pop.genome(i), pop.genome(j), c) for j in range(12)] for i in range(12)])
    assert np.allclose(d, reference, atol=1e-6)



def test_the_first_slots_bound_rules_out_exactly_the_pairs_the_whole_distance_rules_out():
    # Speciation rules most pairs out by the weight differences of their first slots alone; thresholds a
    # relative 1e-12 on either side of the pairs' own distances put pairs just inside and just outside them,
    # well within the bound's margin (1e-9) and well outside the rounding of a sum (~1e-16).
    c = CONFIG.replace(pop_size=200, node_add_prob=0.3, conn_add_prob=0.5)
    pop = evolved(c, 7, 20)
    ref = _Reference(pop, np.arange(0, 200, 5))
    innovation, valid, weight = _genes(pop)
    assert weight.shape[1] > 2 * _BOUND_SLOTS
    slot_column = ref.columns(innovation, valid)
    genome, other = (index.ravel() for index in np.indices((pop.size, ref.count.size)))
    part, matching = (a[genome, other] for a in ref.gene_distance(innovation, valid, slot_column, c))
    c3 = c.compatibility_weight_coefficient
    distance = part + c3 * ref.mean_weight_difference(weight, slot_column, genome, other, matching)
    first = part + c3 * ref.mean_weight_difference(weight[:, :_BOUND_SLOTS], slot_column[:, :_BOUND_SLOTS],
                                                   genome, other, matching)
    assert np.all(first <= distance * (1 + 1e-12))  # a lower bound, up to the rounding of the sums
    for threshold in [*np.quantile(distance, [0.001, 0.01, 0.1, 0.5]), *distance[::499]]:
        for at in (threshold * (1 - 1e-12), threshold * (1 + 1e-12)):
            assert np.sum(first >= at) > 0  # the bound has pairs to rule out
            close = ref.closer_than(at, c3, weight, slot_column, genome, other, part, matching)
            assert np.array_equal(close, distance < at)


def first_within_by_the_matrix(pop, reps, threshold, c):
    """Plain-Python speciation over the whole distance matrix: each genome joins the first representative
    within the threshold, else the first earlier founder within it, else founds a species."""
    to_reps, among = compatibility(pop, reps, c), compatibility(pop, pop, c)
    member, founders = [], []
    for i in range(pop.size):
        within = [j for j in range(reps.size) if to_reps[i, j] < threshold]
        within += [reps.size + f for f, g in enumerate(founders) if among[i, g] < threshold]
        if not within:
            founders.append(i)
            within = [reps.size + len(founders) - 1]
        member.append(within[0])
    return np.array(member)


@pytest.mark.parametrize("changes", [{}, {"compatibility_normalize_min_genes": 0},
                                     {"compatibility_excess_coefficient": 1.3},
                                     {"compatibility_weight_coefficient": 0.0},
                                     {"compatibility_disjoint_coefficient": 0.0}])
def test_speciation_of_an_evolved_population_equals_the_plain_first_within_rule(changes):
    # Hundreds of genomes, many of them close to the threshold: the candidate bounds on the integer gene
    # counts must agree with the float distances pair by pair.
    c = CONFIG.replace(pop_size=300, node_add_prob=0.2, conn_add_prob=0.3, **changes)
    pop = evolved(c, 5, 15)
    reps = pop.take(np.arange(0, 300, 7))
    for threshold in (0.6, 1.5, 3.0):
        species = SpeciesSet(ids=np.arange(reps.size), created=np.zeros(reps.size, np.int64),
                             last_improved=np.zeros(reps.size, np.int64), best_fitness=np.zeros(reps.size),
                             representatives=reps, next_id=reps.size)
        member, result = speciate(pop, species, threshold, c, np.random.default_rng(0), generation=15)
        expected = first_within_by_the_matrix(pop, reps, threshold, c)
        _, renumbered = np.unique(expected, return_inverse=True)  # species without members disappear
        assert np.array_equal(member, renumbered), threshold
        assert result.count == len(np.unique(expected))

def weight_genomes(values):
    """Genomes with the same topology whose weights all equal ``values[i]``: distance = c3 |v_i - v_j|."""
    pop = minimal_population(len(values), 2, 1, True, 4, 4)
    pop.conn_weight[pop.conn_valid] = np.repeat(np.asarray(values, np.float32), 3)
    return pop


def test_speciation_first_species_within_threshold_else_new_species():
    c = CONFIG.replace(compatibility_weight_coefficient=1.0)
    reps = weight_genomes([0.0, 0.8, 100.0])
    species = SpeciesSet(ids=np.array([7, 8, 9]), created=np.zeros(3, np.int64), last_improved=np.array([4, 5, 6]),
                         best_fitness=np.array([1.0, 2.0, 3.0]), representatives=reps, next_id=10)
    pop = weight_genomes([0.5, 1.5, 5.0, 5.5, 10.0, 0.9, 9.5])
    member, result = speciate(pop, species, 1.0, c, np.random.default_rng(0), generation=12)
    # 0.5 is within 1 of both 0.0 and 0.8: the first species. 5.0 and 10.0 found species; 5.5 and 9.5 join them.
    assert member.tolist() == [0, 1, 2, 2, 3, 0, 3]
    assert result.ids.tolist() == [7, 8, 10, 11] and result.next_id == 12  # species 9 got no member
    assert result.last_improved.tolist() == [4, 5, 12, 12] and result.created.tolist() == [0, 0, 12, 12]
    assert result.best_fitness[:2].tolist() == [1.0, 2.0] and np.all(np.isneginf(result.best_fitness[2:]))
    # Representatives are members of their species.
    rep_values = result.representatives.conn_weight[:, 0]
    values = pop.conn_weight[:, 0]
    for s in range(4):
        assert rep_values[s] in values[member == s]


@pytest.mark.parametrize("tie_genes", ["union", "smaller", "either"])
def test_crossover_of_equally_fit_parents_takes_both_or_the_smaller_ones_genes(tie_genes):
    """A (6 genes) and B (5 genes, 2 of them not in A), equally fit: a child of A and B holds the genes of both
    ("union"), exactly B's ("smaller", B has fewer genes), or exactly one parent's, either at random ("either").
    A child with A's genes comes from A x A alone under "smaller" (a quarter of the pairs), also from half of
    the A x B pairs under "either" (a half)."""
    c = CONFIG.replace(mutate_only_prob=0.0, crossover_tie_genes=tie_genes, node_add_prob=0.0, conn_add_prob=0.0,
                       interspecies_mating_rate=0.0)
    pop = Population.from_genomes([A, B], node_capacity=8, conn_capacity=16)
    record = InnovationRecord.from_population(pop, next_node_id=6)
    nxt, _ = reproduce(pop, Fitness.clean(np.ones(2)), np.zeros(2, np.int64), np.array([400]), c,
                       np.random.default_rng(0), record, {})
    validate(nxt)
    genes = {frozenset(nxt.genome(i).conn_innovation.tolist()) for i in range(nxt.size)}
    a, b = frozenset(A.conn_innovation.tolist()), frozenset(B.conn_innovation.tolist())
    share_a = np.mean([frozenset(nxt.genome(i).conn_innovation.tolist()) == a for i in range(nxt.size)])
    if tie_genes == "union":
        assert a | b in genes
    else:  # 400 children: 4 standard deviations of the binomial shares 0.25 and 0.5
        assert genes == {a, b}
        assert share_a < 0.34 if tie_genes == "smaller" else 0.4 < share_a < 0.6


def test_species_champions_are_the_best_member_of_every_species():
    from jaxneat.species import species_champions

    rng = np.random.default_rng(4)
    member = rng.permutation(np.repeat(np.arange(7), rng.integers(1, 9, 7)))
    score = rng.integers(0, 4, member.size).astype(float)  # many ties: the lowest index wins
    champions = species_champions(score, member, 7)
    for s in range(7):
        members = [i for i in range(member.size) if member[i] == s]
        assert champions[s] == max(members, key=lambda i: (score[i], -i))


def test_champion_representatives_are_what_the_next_speciation_compares_with(monkeypatch):
    import jaxneat.neat as neat_module
    from jaxneat.species import species_champions

    seen = []

    def recording(pop, species, *args):
        seen.append(species)
        return speciate(pop, species, *args)

    monkeypatch.setattr(neat_module, "speciate", recording)
    # Weights spread by fitness and a small threshold: several species of several members (so that a random
    # representative is rarely the champion; with species_representative = "random" this test fails).
    neat = NEAT(CONFIG.replace(species_representative="champion", pop_size=40, compatibility_threshold=0.5))
    state = neat.init(0)
    fitness = np.random.default_rng(0).random(40)
    state.population.conn_weight[state.population.conn_valid] += fitness.repeat(3).astype(np.float32)
    nxt, info = neat.tell(state, fitness)
    offspring_species = seen[-1]
    champions = species_champions(fitness, state.member_species, state.species.count)
    kept = [np.flatnonzero(state.species.ids == i)[0] for i in offspring_species.ids]
    assert len(kept) >= 2
    expected = state.population.take(champions[kept])
    assert np.array_equal(offspring_species.representatives.conn_weight, expected.conn_weight)


def neat_python_distance(g, h, c):
    """neat-python 2.0's DefaultGenome.distance, written out in plain Python: node genes (output and hidden
    nodes) matched by id, connection genes by their (in, out) pair (neat-python's keys)."""
    def part(a, b, gene_distance):
        if not a and not b:
            return 0.0
        disjoint = sum(k not in b for k in a) + sum(k not in a for k in b)
        homologous = sum(gene_distance(a[k], b[k]) for k in a if k in b) * c.compatibility_weight_coefficient
        return (homologous + c.compatibility_disjoint_coefficient * disjoint) / max(len(a), len(b))

    def nodes(x):
        return {int(i): (float(bias), float(response), int(activation)) for i, kind, bias, response, activation
                in zip(x.node_id, x.node_kind, x.node_bias, x.node_response, x.node_activation) if kind in (2, 3)}

    def connections(x):
        return {(int(i), int(o)): (float(w), bool(e)) for i, o, w, e in zip(x.conn_in, x.conn_out, x.conn_weight,
                                                                             x.conn_enabled)}

    node_gene = lambda p, q: abs(p[0] - q[0]) + abs(p[1] - q[1]) + (p[2] != q[2])  # noqa: E731
    conn_gene = lambda p, q: abs(p[0] - q[0]) + (p[1] != q[1])  # noqa: E731
    return part(nodes(g), nodes(h), node_gene) + part(connections(g), connections(h), conn_gene)


NEAT_PYTHON = NEATConfig.preset("neat-python", num_inputs=2, num_outputs=1)


def test_neat_python_distance_matches_a_plain_transcription():
    c = NEAT_PYTHON.replace(pop_size=60, node_add_prob=0.4, conn_add_prob=0.5, activation_mutate_rate=0.3,
                            activation_options=("neat_python_sigmoid", "tanh"), compatibility_distance="neat-python")
    pop = evolved(c, 2, 15)
    assert pop.hidden_count().max() >= 2 and np.any(pop.conn_valid & ~pop.conn_enabled)
    # the preset numbers genes per generation: some (in, out) pairs hold several innovation numbers here, and
    # matching those by innovation would give other distances
    assert some_pair_holds_several_numbers(pop)
    d = compatibility(pop, pop, c)
    expected = np.array([[neat_python_distance(pop.genome(i), pop.genome(j), c) for j in range(pop.size)]
                         for i in range(pop.size)])
    np.testing.assert_allclose(d, expected, rtol=1e-12, atol=1e-12)
    assert np.all(np.diag(d) == 0) and d.max() > 1.0


def neat_python_speciation(pop, representatives, threshold, c, distance=brute_distance):
    """neat-python 2.0's DefaultSpeciesSet.speciate, written out in plain Python from its description, with
    ``distance`` (the paper's, or neat_python_distance): (each genome's species, the genomes representing the
    species)."""
    genomes = [pop.genome(g) for g in range(pop.size)]
    distance = lambda g, h, measure=distance: measure(genomes[g], h, c)  # noqa: E731
    unspeciated = list(range(pop.size))
    reps, members = [], []
    for rep in representatives:  # every species takes the genome closest to its representative
        chosen = min(unspeciated, key=lambda g: distance(g, rep))  # ties: the first
        unspeciated.remove(chosen)
        reps.append(chosen)
        members.append([chosen])
    for g in unspeciated:  # then the closest species within the threshold, or a new one
        candidates = [(distance(g, genomes[r]), s) for s, r in enumerate(reps)]
        within = [(d, s) for d, s in candidates if d < threshold]
        if within:
            members[min(within)[1]].append(g)
        else:
            reps.append(g)
            members.append([g])
    member = np.empty(pop.size, np.int64)
    for s, group in enumerate(members):
        member[group] = s
    return member, reps


@pytest.mark.parametrize("distance", ["paper", "neat-python"])
def test_neat_python_speciation_equals_a_plain_transcription(distance):
    c = CONFIG.replace(pop_size=120, node_add_prob=0.2, conn_add_prob=0.3, speciation="neat-python",
                       compatibility_distance=distance, compatibility_normalize_min_genes=0, bias_init_stdev=0.5,
                       bias_mutate_rate=0.5, bias_mutate_power=0.3)
    pop = evolved(c, 5, 12)
    reps = evolved(c, 6, 12).take(np.arange(0, 120, 11))  # another population's genomes as the old species
    species = SpeciesSet(ids=np.arange(reps.size) + 3, created=np.zeros(reps.size, np.int64),
                         last_improved=np.zeros(reps.size, np.int64), best_fitness=np.zeros(reps.size),
                         representatives=reps, next_id=reps.size + 3)
    founded = []
    for threshold in (0.6, 1.5, 3.0):
        member, result = speciate(pop, species, threshold, c, np.random.default_rng(0), generation=12)
        expected, expected_reps = neat_python_speciation(pop, [reps.genome(i) for i in range(reps.size)], threshold,
                                                         c, brute_distance if distance == "paper" else
                                                         neat_python_distance)
        assert member.tolist() == expected.tolist(), threshold
        assert result.count == len(expected_reps) >= reps.size  # no old species disappears
        assert result.ids[:reps.size].tolist() == species.ids.tolist()
        np.testing.assert_array_equal(result.representatives.conn_weight,
                                      pop.take(np.array(expected_reps)).conn_weight)
        founded.append(len(expected_reps) - reps.size)
        assert np.bincount(expected).max() > 1  # species of several members
    assert founded[0] > 10 * max(founded[-1], 1)  # many new species at the small threshold, few at the large

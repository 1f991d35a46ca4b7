"""Reproduction (jaxneat.reproduction): fitness sharing, offspring allocation, non-finite fitness, elites and
parents of the next generation."""

import dataclasses

import numpy as np
import pytest

from jaxneat.genome import validate
from jaxneat.innovation import InnovationRecord
from jaxneat.reproduction import Fitness, adjusted_fitness, allocate_offspring, neat_python_offspring, reproduce
from test_neat_species import CONFIG, weight_genomes


def test_fitness_sharing_and_offspring_allocation():
    fitness = Fitness.clean(np.array([1.0, 2.0, 3.0, 4.0, 10.0]))
    member = np.array([0, 0, 1, 1, 2])
    adjusted = adjusted_fitness(fitness, member, 3, CONFIG)
    assert adjusted.tolist() == [0.5, 1.0, 1.5, 2.0, 10.0]
    shares = np.bincount(member, adjusted)
    sizes = np.bincount(member)
    # Exact shares 10 * [1.5, 3.5, 10] / 15 = [1, 2.33, 6.67]: floors [1, 2, 6], the remainder to the largest
    # fraction.
    assert allocate_offspring(shares, sizes, np.ones(3, bool), 10).tolist() == [1, 2, 7]
    assert allocate_offspring(shares, sizes, np.array([True, True, False]), 10).tolist() == [3, 7, 0]
    assert allocate_offspring(np.zeros(3), sizes, np.ones(3, bool), 5).tolist() == [2, 2, 1]
    shifted = adjusted_fitness(fitness, member, 3, CONFIG.replace(fitness_offset="min"))
    assert shifted.tolist() == [0.0, 0.5, 1.0, 1.5, 9.0]


def neat_python_spawn(fitness, member, allowed, pop_size, minimum):
    """neat-python 2.0's offspring per species (DefaultReproduction.reproduce's adjusted fitness, compute_spawn,
    _adjust_spawn_exact), written out in plain Python from its description; None where neat-python raises."""
    species = [s for s in range(len(allowed)) if allowed[s]]
    members = {s: [] for s in species}
    for f, m in zip(fitness.tolist(), member.tolist()):
        if m in members:
            members[m].append(f)
    everyone = [f for s in species for f in members[s]]
    low, spread = min(everyone), max(1.0, max(everyone) - min(everyone))
    adjusted = [(sum(members[s]) / len(members[s]) - low) / spread for s in species]
    total_adjusted = sum(adjusted)
    if len(species) * minimum > pop_size:
        return None
    amounts = []
    for af, previous in zip(adjusted, [len(members[s]) for s in species]):
        target = max(minimum, af / total_adjusted * pop_size) if total_adjusted > 0 else minimum
        half = (target - previous) * 0.5
        step = int(round(half))
        amounts.append(previous + (step if step != 0 else (1 if half > 0 else -1 if half < 0 else 0)))
    norm = pop_size / sum(amounts)
    amounts = [max(minimum, int(round(n * norm))) for n in amounts]
    difference = pop_size - sum(amounts)
    indexed = sorted(enumerate(amounts), key=lambda x: x[1], reverse=difference < 0)
    i = 0
    while difference != 0:
        index, value = indexed[i]
        if difference > 0:
            value, difference = value + 1, difference - 1
        elif value > minimum:
            value, difference = value - 1, difference + 1
        amounts[index] = value
        indexed[i] = (index, value)
        i = (i + 1) % len(indexed)
        if difference < 0 and i == 0:
            return None  # neat-python: one pass of removals, then an error
    out = [0] * len(allowed)
    for s, n in zip(species, amounts):
        out[s] = n
    return out


def test_neat_python_allocation_matches_a_plain_python_transcription():
    rng = np.random.default_rng(0)
    compared = fallback = 0
    for case in range(3000):
        k = int(rng.integers(1, 40))
        pop_size = int(rng.integers(k, 400))
        member = np.sort(np.concatenate([np.arange(k), rng.integers(0, k, pop_size - k)]))
        fitness = rng.choice([rng.normal(0, 5, pop_size), rng.random(pop_size), rng.integers(0, 4, pop_size) * 0.25])
        allowed = rng.random(k) < 0.8
        allowed[rng.integers(k)] = True
        minimum = int(rng.integers(1, 4))
        got = neat_python_offspring(Fitness.clean(fitness), member, k, allowed, pop_size, minimum)
        assert got.sum() == pop_size and np.all(got[~allowed] == 0), case
        expected = neat_python_spawn(fitness, member, allowed, pop_size, minimum)
        if expected is None:  # neat-python stops here; the minimum is lowered or the removals go on
            fallback += 1
            assert np.all(got[allowed] >= min(minimum, pop_size // allowed.sum())), case
        else:
            compared += 1
            assert got.tolist() == expected, case
    assert compared > 2000 and fallback > 20


def test_non_finite_fitness_is_worst_and_shares_nothing():
    fitness = Fitness.clean(np.array([3.0, np.nan, 1.0, np.inf]))
    assert fitness.finite.tolist() == [True, False, True, False]
    assert fitness.value.tolist() == [3.0, 1.0, 1.0, 1.0]
    assert np.argsort(-fitness.score, kind="stable").tolist()[:2] == [0, 2]
    adjusted = adjusted_fitness(fitness, np.array([0, 0, 1, 1]), 2, CONFIG)
    assert adjusted.tolist() == [1.5, 0.0, 0.5, 0.0]
    with pytest.raises(ValueError, match="fitness: negative"):
        adjusted_fitness(Fitness.clean(np.array([-1.0, 1.0])), np.array([0, 0]), 1, CONFIG)


def test_reproduce_keeps_size_copies_champions_and_selects_survivors():
    c = CONFIG.replace(mutate_only_prob=1.0, weight_mutate_genome_prob=0.0, node_add_prob=0.0, conn_add_prob=0.0,
                       survival_threshold=0.2)
    pop = weight_genomes(np.arange(20) / 10)
    member = np.array([0] * 12 + [1] * 8)
    fitness = Fitness.clean(np.arange(20, dtype=float))
    record = InnovationRecord.from_population(pop, next_node_id=4)
    offspring = np.array([9, 11])
    nxt, _ = reproduce(pop, fitness, member, offspring, c, np.random.default_rng(0), record, {})
    validate(nxt)
    values = nxt.conn_weight[:, 0]
    assert nxt.size == 20
    assert values[0] == pop.conn_weight[11, 0] and values[9] == pop.conn_weight[19, 0]  # champions first
    # Parents: the best max(2, ceil(0.2 * size)) members: 3 of species 0 (genomes 9-11), 2 of species 1 (18, 19).
    assert set(values[1:9]) <= set(pop.conn_weight[9:12, 0]) and set(values[10:]) <= set(pop.conn_weight[18:20, 0])
    small = dataclasses.replace(c, elitism_min_species_size=9)  # species 1 (8 members) gets no elite
    nxt, _ = reproduce(pop, fitness, member, offspring, small, np.random.default_rng(1), record, {})
    assert nxt.conn_weight[0, 0] == pop.conn_weight[11, 0]
    assert set(nxt.conn_weight[9:, 0]) <= set(pop.conn_weight[18:20, 0])


@pytest.mark.parametrize("mate_only_prob", [0.0, 0.5])
def test_mate_only_prob_leaves_crossovers_of_different_parents_unmutated(mate_only_prob):
    """Parents: genomes 0 and 2 carry the same genes (weights 1), genome 1 weights 2. A crossover child of
    1 with 0 or 2 has weights in {1, 2} unless mutated; of the 9 equally likely ordered parent pairs 4 have
    different genes, so a fraction mate_only_prob * 4/9 of the children stays unmutated."""
    c = CONFIG.replace(mutate_only_prob=0.0, mate_only_prob=mate_only_prob, survival_threshold=1.0,
                       weight_mutate_genome_prob=1.0, weight_mutate_rate=1.0, weight_replace_rate=0.0,
                       node_add_prob=0.0, conn_add_prob=0.0, interspecies_mating_rate=0.0)
    pop = weight_genomes([1.0, 2.0, 1.0])
    record = InnovationRecord.from_population(pop, next_node_id=4)
    n = 3000
    nxt, _ = reproduce(pop, Fitness.clean(np.ones(3)), np.zeros(3, np.int64), np.array([n]), c,
                       np.random.default_rng(0), record, {})
    weights = nxt.conn_weight[nxt.conn_valid].reshape(n, 3)
    unmutated = np.all((weights == 1.0) | (weights == 2.0), axis=1)
    if mate_only_prob == 0:
        assert not unmutated.any()
    else:  # 5 standard deviations of a binomial rate 2/9 over 3000 children: 0.038
        assert abs(unmutated.mean() - mate_only_prob * 4 / 9) < 0.038
    # Unmutated children mix both parents' weights (never a copy of one genome from a same-gene pair only).
    if mate_only_prob:
        mixed = unmutated & np.any(weights == 1.0, axis=1) & np.any(weights == 2.0, axis=1)
        assert mixed.sum() > 0.5 * unmutated.sum()

"""Species stagnation (jaxneat.stagnation): a species that has not improved for max_stagnation generations is
marked stagnant, except the species_elitism best."""

import numpy as np

from jaxneat import stagnation
from jaxneat.species import SpeciesSet
from test_neat_species import CONFIG, weight_genomes


def test_stagnation_and_species_elitism():
    c = CONFIG.replace(max_stagnation=3, species_elitism=1)
    reps = weight_genomes([0.0, 1.0, 2.0])
    species = SpeciesSet(np.arange(3), np.zeros(3, np.int64), np.zeros(3, np.int64), np.full(3, -np.inf), reps, 3)
    member = np.array([0, 1, 2])
    stagnant = None
    for generation, fitness in enumerate([[1, 5, 2], [2, 5, 2], [3, 5, 2], [4, 5, 2]]):
        species, stagnant, value = stagnation.update(species, np.array(fitness, float), member, generation, c)
    # Species 0 improved every generation; species 1 and 2 last improved at generation 0 (3 generations ago);
    # species 1 is the best species and protected.
    assert species.last_improved.tolist() == [3, 0, 0]
    assert stagnant.tolist() == [False, False, True]


def test_generations_since_record_counts_generations_without_a_new_best():
    since, record = 0, None
    counts = []
    for best in [1.0, 3.0, 3.0, 2.0, None, 3.5, 3.5]:
        since = stagnation.generations_since_record(best, record, since)
        record = best if best is not None and (record is None or best > record) else record
        counts.append(since)
    assert counts == [0, 0, 1, 2, 3, 0, 1]  # equal to the record is no record; no finite fitness neither


def test_refocused_offspring_go_to_the_two_species_with_the_best_members():
    member = np.array([0, 0, 1, 1, 2, 3, 3])
    fitness = np.array([1.0, 9.0, 2.0, 3.0, 9.0, 8.0, 0.0])  # species 0 and 2 tie at 9: species order
    assert stagnation.refocused_offspring(fitness, member, 4, 151).tolist() == [76, 0, 75, 0]
    assert stagnation.refocused_offspring(np.ones(3), np.zeros(3, np.int64), 1, 10).tolist() == [10]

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

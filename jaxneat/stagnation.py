"""Species stagnation (Stanley & Miikkulainen 2002, section 4.1): a species whose fitness has not improved for
``max_stagnation`` generations may not reproduce, except the ``species_elitism`` best species.

The species fitness is the best (``species_fitness_func = "max"``) or mean member fitness.

Population stagnation (``population_stagnation`` > 0; Stanley's reference code calls it delta coding): when
the population's best fitness has not beaten its record for that many generations, the whole next generation
comes from the champions of the two best species, half each, and the count starts again.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from jaxneat.config import NEATConfig
from jaxneat.species import SpeciesSet


def species_fitness(fitness: np.ndarray, member: np.ndarray, count: int, func: str) -> np.ndarray:
    """(k,) fitness of each species from the members' (finite) fitness."""
    if func == "max":
        best = np.full(count, -np.inf)
        np.maximum.at(best, member, fitness)
        return best
    return np.bincount(member, fitness, count) / np.maximum(np.bincount(member, minlength=count), 1)


def update(species: SpeciesSet, fitness: np.ndarray, member: np.ndarray, generation: int,
           config: NEATConfig) -> tuple[SpeciesSet, np.ndarray, np.ndarray]:
    """Record this generation's species fitness; returns the updated set, the (k,) stagnant mask and the
    species fitness. ``fitness`` must be finite (non-finite values already replaced by the worst)."""
    value = species_fitness(fitness, member, species.count, config.species_fitness_func)
    improved = value > species.best_fitness
    species = dataclasses.replace(
        species,
        best_fitness=np.where(improved, value, species.best_fitness),
        last_improved=np.where(improved, generation, species.last_improved),
    )
    stagnant = generation - species.last_improved >= config.max_stagnation
    protected = np.argsort(-value, kind="stable")[:config.species_elitism]
    stagnant[protected] = False
    return species, stagnant, value


def generations_since_record(best: float | None, record: float | None, previous: int) -> int:
    """Generations since the population's best fitness last beat its record: 0 when this generation's best
    (None: no finite fitness) beats ``record`` (None: nothing evaluated before), else ``previous`` + 1."""
    if best is not None and (record is None or best > record):
        return 0
    return previous + 1


def refocused_offspring(fitness: np.ndarray, member: np.ndarray, count: int, total: int) -> np.ndarray:
    """(k,) offspring of a stagnant population: the two species with the best members (ties: species
    order) get half of ``total`` each (the best one the larger half), the others none."""
    best = species_fitness(fitness, member, count, "max")
    top = np.argsort(-best, kind="stable")[:2]
    offspring = np.zeros(count, np.int64)
    offspring[top] = [total - total // 2, total // 2] if top.size == 2 else total
    return offspring

"""One generation of NEAT reproduction over the whole population (Stanley & Miikkulainen 2002, 3.3 and 4.1).

Explicit fitness sharing: a genome's adjusted fitness is its (offset) fitness divided by its species' size,
and every species gets offspring in proportion to the sum of its members' adjusted fitness (largest
remainder rounding, so the population size stays exact). Stagnant species get none. Within a species the
members are ranked by fitness; the best ``survival_threshold`` fraction (at least 2) may be parents; the best
``elitism`` members of species with at least ``elitism_min_species_size`` members are copied unchanged;
``mutate_only_prob`` of the other offspring are mutated copies of one parent, the rest are crossovers, whose
second parent comes from another species with probability ``interspecies_mating_rate``; parents of equal
fitness pass on the disjoint and excess genes of both, of the smaller one, or of either at random
(``crossover_tie_genes``; either: the first parent drawn, both being random survivors). Every offspring that
is not an elite is mutated, except a ``mate_only_prob`` fraction of the crossovers (whose parents differ).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from jaxneat.arrays import group_ranks
from jaxneat.config import NEATConfig
from jaxneat.crossover import crossover
from jaxneat.genome import Population
from jaxneat.innovation import InnovationRecord
from jaxneat.mutation import mutate


@dataclasses.dataclass(frozen=True)
class Fitness:
    """A generation's fitness, cleaned: non-finite values are the worst and contribute nothing to sharing."""

    value: np.ndarray  # (P,) float64, non-finite entries replaced by the worst finite value
    finite: np.ndarray  # (P,) bool

    @classmethod
    def clean(cls, raw: np.ndarray) -> "Fitness":
        finite = np.isfinite(raw)
        worst = raw[finite].min() if finite.any() else 0.0
        return cls(np.where(finite, raw, worst), finite)

    @property
    def score(self) -> np.ndarray:
        """Fitness for ranking: non-finite genomes below every finite one."""
        return np.where(self.finite, self.value, -np.inf)


def adjusted_fitness(fitness: Fitness, member: np.ndarray, count: int, config: NEATConfig) -> np.ndarray:
    """(P,) shared fitness: (fitness - offset) / species size; 0 for non-finite fitness."""
    if config.fitness_offset == "zero":
        if np.any(fitness.finite & (fitness.value < 0)):
            raise ValueError("fitness: negative values with fitness_offset = 'zero' (sharing needs fitness "
                             ">= 0); use fitness_offset = 'min' for fitness that can be negative")
        offset = 0.0
    else:
        offset = fitness.value.min()
    sizes = np.bincount(member, minlength=count)
    return np.where(fitness.finite, fitness.value - offset, 0.0) / sizes[member]


def allocate_offspring(shares: np.ndarray, sizes: np.ndarray, allowed: np.ndarray, total: int) -> np.ndarray:
    """(k,) offspring per species, proportional to ``shares`` among ``allowed`` species, summing to
    ``total`` (largest remainder; proportional to species size when every share is 0)."""
    shares = np.where(allowed, shares, 0.0)
    if shares.sum() <= 0:
        shares = np.where(allowed, sizes, 0).astype(np.float64)
    exact = total * shares / shares.sum()
    offspring = np.floor(exact).astype(np.int64)
    remainder = total - int(offspring.sum())
    offspring[np.argsort(-(exact - offspring), kind="stable")[:remainder]] += 1
    return offspring


def neat_python_offspring(fitness: Fitness, member: np.ndarray, count: int, allowed: np.ndarray, total: int,
                          minimum: int) -> np.ndarray:
    """(k,) offspring per species by neat-python's rule (``offspring_allocation = "neat-python"``), 0 for the
    species not ``allowed`` (stagnant).

    A species' adjusted fitness is its mean member fitness minus the lowest fitness among the allowed
    species' members, over their fitness range (at least 1). Its target is that share of ``total``, at least
    ``minimum``; it moves half the way from its current size there (rounded half to even, at least one
    genome when the target differs); the amounts are rescaled to ``total``, rounded, kept at ``minimum``, and
    the difference that is left goes one genome at a time to the smallest species first (or comes from the
    largest first, none below ``minimum``), as neat-python 2.0's ``compute_spawn`` and
    ``_adjust_spawn_exact``. Where neat-python stops with an error (more species than ``total / minimum``),
    the minimum here is lowered to ``total // k``; where its one pass of removals falls short, more follow.
    """
    chosen = np.flatnonzero(allowed)
    sizes = np.bincount(member, minlength=count)
    values = fitness.value[allowed[member]]
    lowest = values.min()
    spread = max(1.0, values.max() - lowest)
    mean = np.bincount(member, fitness.value, count)[chosen] / sizes[chosen]
    adjusted = (mean - lowest) / spread
    previous = sizes[chosen]
    minimum = min(minimum, total // chosen.size)
    adjusted_sum = adjusted.sum()
    target = np.maximum(minimum, adjusted / adjusted_sum * total) if adjusted_sum > 0 else \
        np.full(chosen.size, float(minimum))
    half_way = (target - previous) * 0.5
    step = np.rint(half_way)  # Python's round: halves to even
    spawn = previous + np.where(step != 0, step, np.sign(half_way))
    spawn = np.maximum(minimum, np.rint(spawn * (total / spawn.sum()))).astype(np.int64)
    difference = total - int(spawn.sum())
    if difference > 0:  # round robin over the species by size, smallest first (ties: species order)
        order = np.argsort(spawn, kind="stable")
        spawn[order] += difference // order.size
        spawn[order[:difference % order.size]] += 1
    elif difference < 0:  # passes over the species by size, largest first (ties: species order)
        order = np.argsort(-spawn, kind="stable")
        while difference < 0:
            above = order[spawn[order] > minimum][:-difference]
            spawn[above] -= 1
            difference += above.size
    offspring = np.zeros(count, np.int64)
    offspring[chosen] = spawn
    return offspring


def same_genes(pop: Population, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Whether genomes a[i] and b[i] hold the same connection genes with the same weights (compatibility
    distance 0: crossing them only copies them). Genes are sorted by innovation, so slots line up."""
    width = int(pop.conn_count[np.concatenate([a, b])].max(initial=0))
    valid_a, valid_b = pop.conn_valid[a, :width], pop.conn_valid[b, :width]
    same = (valid_a == valid_b) & (~valid_a | ((pop.conn_innovation[a, :width] == pop.conn_innovation[b, :width])
                                               & (pop.conn_weight[a, :width] == pop.conn_weight[b, :width])))
    return np.all(same, axis=1)


def reproduce(pop: Population, fitness: Fitness, member: np.ndarray, offspring: np.ndarray,
              config: NEATConfig, rng: np.random.Generator, record: InnovationRecord,
              counts: dict, max_parents: int | None = None) -> tuple[Population, InnovationRecord]:
    """The next generation: ``offspring[s]`` children of each species s, grouped by species (elites first).
    ``max_parents``: at most this many of each species' best members are parents (1: its champion alone)."""
    k = len(offspring)
    score = fitness.score
    order = np.lexsort((-score, member))  # by species, best first (ties by genome index)
    sizes = np.bincount(member, minlength=k)
    starts = np.cumsum(sizes) - sizes
    survivors = np.minimum(sizes, np.maximum(2, np.ceil(config.survival_threshold * sizes))).astype(np.int64)
    if max_parents is not None:
        survivors = np.minimum(survivors, max_parents)
    elites = np.where(sizes >= config.elitism_min_species_size,
                      np.minimum(np.minimum(config.elitism, sizes), offspring), 0)
    children = offspring - elites

    elite_species = np.repeat(np.arange(k), elites)
    elite_parent = order[starts[elite_species] + group_ranks(elites)]
    species_of = np.repeat(np.arange(k), children)
    m = species_of.size

    def pick(species):
        return order[starts[species] + (rng.random(species.size) * survivors[species]).astype(np.int64)]

    mutate_only = rng.random(m) < config.mutate_only_prob
    first = pick(species_of)
    partner = pick(species_of)
    interspecies = np.zeros(m, bool)
    if k > 1:
        elsewhere = (species_of + 1 + (rng.random(m) * (k - 1)).astype(np.int64)) % k
        far_partner = pick(elsewhere)
        interspecies = rng.random(m) < config.interspecies_mating_rate
        partner = np.where(interspecies, far_partner, partner)
    tie = score[partner] == score[first]
    second_better = score[partner] > score[first]
    if config.crossover_tie_genes == "smaller":
        gene_count = pop.conn_count
        second_better |= tie & (gene_count[partner] < gene_count[first])
    fitter = np.where(second_better, partner, first)
    other = np.where(second_better, first, partner)
    union = tie & (partner != first) & (config.crossover_tie_genes == "union")
    crossing = ~mutate_only

    # Output order: per species, elites then children.
    out_starts = np.cumsum(offspring) - offspring
    elite_rows = out_starts[elite_species] + group_ranks(elites)
    child_rows = out_starts[species_of] + elites[species_of] + group_ranks(children)
    source = np.empty(int(offspring.sum()), np.int64)
    source[elite_rows] = elite_parent
    source[child_rows] = np.where(crossing, fitter, first)
    nxt = pop.take(source)
    if crossing.any():
        nxt = crossover(nxt, child_rows[crossing], pop, other[crossing], union[crossing], config, rng, counts)
    mutated = np.ones(nxt.size, bool)
    mutated[elite_rows] = False
    if config.mate_only_prob > 0:
        unmutated = crossing & (rng.random(m) < config.mate_only_prob)
        unmutated[unmutated] = ~same_genes(pop, first[unmutated], partner[unmutated])
        mutated[child_rows[unmutated]] = False
    nxt, record = mutate(nxt, mutated, config, rng, record, counts)
    counts["interspecies"] = counts.get("interspecies", 0) + int(np.sum(crossing & interspecies))
    return nxt, record

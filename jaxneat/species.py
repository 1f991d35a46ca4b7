"""Compatibility distance and speciation (Stanley & Miikkulainen 2002, section 3.3).

delta = c1 E / N + c2 D / N + c3 W, with E excess and D disjoint genes, W the mean absolute weight difference
of the matching genes and N the gene count of the larger genome (1 while it has fewer than
``compatibility_normalize_min_genes`` genes). All valid genes count, enabled or not.

Speciation: every genome joins the first species (in species order) whose representative, a random member of
that species in the previous generation (or its best member: ``species_representative``), lies within the
threshold; otherwise it founds a new species. The distances to all representatives are computed at once;
genomes that found new species are resolved in blocks of candidate founders, with one distance matrix per
block. ``speciation = "neat-python"`` and ``compatibility_distance = "neat-python"`` give neat-python 2.0's rule
and distance instead (``speciate``, ``compatibility``).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from jaxneat.arrays import group_ranks, run_starts, unique
from jaxneat.config import NEATConfig
from jaxneat.genome import Population
from jaxneat.innovation import pair_keys
from jaxneat.node_distance import node_distance


class _Reference:
    """k reference genomes (species representatives) prepared for distances to many genomes.

    Columns are the innovations present in the references only; a genome's other genes (and its empty
    slots) go to one extra, empty column. Presence is held transposed, one row per column, so the matching
    genes of many genomes are counted by gathering one row per gene slot: R x k work per slot, and genomes
    have few slots next to the width of a bitset over every innovation. Weights and presence are also held
    row by row and flat, so the genes of a (genome, reference) pair are one gather each.
    """

    def __init__(self, ref: Population, rows=None, enabled: bool = False, by_pair: bool = False):
        innovation, valid, weight = _genes(ref, rows, by_pair)
        self.innovations = unique(innovation[valid])[0]
        self.count = valid.sum(axis=1, dtype=np.int32)
        k, width = valid.shape[0], self.innovations.size
        r, slot = np.nonzero(valid)
        column = np.searchsorted(self.innovations, innovation[r, slot])
        present = np.zeros((k, width), bool)
        present[r, column] = True
        self.present = present
        # A count of matching genes never exceeds the reference's gene count: the smallest exact type.
        self.present_by_column = np.zeros((width + 1, k), np.min_scalar_type(int(self.count.max(initial=0))))
        self.present_by_column[:width] = present.T
        self.flat_weight = np.zeros((k, width + 1), np.float32)
        self.flat_weight[r, column] = weight[r, slot]
        self.flat_weight = self.flat_weight.ravel()
        self.flat_present = np.zeros((k, width + 1), np.float32)
        self.flat_present[:, :width] = present
        self.flat_present = self.flat_present.ravel()
        self.index_type = np.int32 if k * (width + 1) < 2**31 else np.int64  # of the flat tables' indices
        if enabled:  # the enabled flags too (neat-python's distance counts those that differ)
            flags = ref.conn_enabled if rows is None else ref.conn_enabled.take(rows, axis=0)
            self.flat_enabled = np.zeros((k, width + 1), bool)
            self.flat_enabled[r, column] = flags[r, slot]
            self.flat_enabled = self.flat_enabled.ravel()
        self.last = _last_innovations(innovation, self.count)

    def columns(self, innovation: np.ndarray, valid: np.ndarray) -> np.ndarray:
        """Reference column of every gene slot (R, C); the empty column for unknown genes and empty slots."""
        width = self.innovations.size
        if width == 0:
            return np.zeros(innovation.shape, self.index_type)
        column = np.minimum(np.searchsorted(self.innovations, innovation), width - 1).astype(self.index_type)
        return np.where(valid & (self.innovations[column] == innovation), column, self.index_type(width))

    def matching(self, slot_column):
        """(R, k) matching genes of every genome and reference, in the smallest exact unsigned type."""
        matching = np.zeros((slot_column.shape[0], self.count.size), self.present_by_column.dtype)
        for slot in range(slot_column.shape[1]):
            matching += self.present_by_column[slot_column[:, slot]]
        return matching

    def gene_distance(self, innovation, valid, slot_column, config):
        """(R, k) gene-count part c1 E / N + c2 D / N and the number of matching genes."""
        matching = self.matching(slot_column).astype(np.int32)
        count = valid.sum(axis=1, dtype=np.int32)
        c1, c2 = config.compatibility_excess_coefficient, config.compatibility_disjoint_coefficient
        part = (count[:, None] + self.count[None, :] - 2 * matching).astype(np.float64)  # E + D
        part *= c2
        if c1 != c2:  # c1 E + c2 D = c2 (E + D) + (c1 - c2) E
            part += (c1 - c2) * self.excess(innovation, valid, count)
        divisor = _normaliser(int(max(count.max(initial=0), self.count.max(initial=0))), config)
        if divisor is not None:
            part /= divisor[np.maximum(count[:, None], self.count[None, :])]
        return part, matching

    def candidates(self, innovation, valid, slot_column, threshold, config):
        """The pairs (genome, reference) whose gene-count part is below ``threshold``, in row-major order:
        (genome index, reference index, gene-count part, matching genes), the part with the same float64
        arithmetic as ``gene_distance``.

        With c1 = c2 the part is c2 (E + D) / N, so a pair is a candidate exactly when its integer E + D is
        below a bound that depends only on N: the test runs on small integers, and the float part is
        computed for the candidates only.
        """
        c1, c2 = config.compatibility_excess_coefficient, config.compatibility_disjoint_coefficient
        if c1 != c2:
            part, matching = self.gene_distance(innovation, valid, slot_column, config)
            genome, ref = np.nonzero(part < threshold)
            return genome, ref, part[genome, ref], matching[genome, ref]
        matching = self.matching(slot_column)
        count = valid.sum(axis=1, dtype=np.int32)
        most = int(max(count.max(initial=0), self.count.max(initial=0)))
        small = np.min_scalar_type(2 * most + 1)  # holds E + D and the bounds below
        differing = count.astype(small)[:, None] + self.count.astype(small)[None, :]
        differing -= matching
        differing -= matching  # E + D
        divisor = _normaliser(most, config)
        # bound[n]: the candidates' E + D are below it when the larger gene count is n. It never decreases
        # with n, so the bound at the larger count of a pair is the larger of the two counts' bounds.
        bound = _below_counts(c2, np.ones(most + 1, np.int64) if divisor is None else divisor, threshold,
                              2 * most).astype(small)
        genome, ref = np.nonzero(differing < np.maximum(bound[count][:, None], bound[self.count][None, :]))
        part = differing[genome, ref].astype(np.float64)
        part *= c2
        if divisor is not None:
            part /= divisor[np.maximum(count[genome], self.count[ref])]
        return genome, ref, part, matching[genome, ref].astype(np.int32)

    def excess(self, innovation, valid, count):
        """(R, k) excess genes: a genome's genes beyond a reference's last innovation, and vice versa."""
        n_genomes, k = valid.shape[0], self.last.size
        # Rank every gene among the references' sorted last innovations and count per genome and rank.
        order = np.argsort(self.last, kind="stable")
        rank = np.searchsorted(self.last[order], innovation, side="left")  # references with last < gene
        rank = np.where(valid, rank, k + 1)
        histogram = np.bincount((np.arange(n_genomes)[:, None] * (k + 2) + rank).ravel(),
                                minlength=n_genomes * (k + 2)).reshape(n_genomes, k + 2)
        beyond = np.cumsum(histogram[:, k::-1], axis=1)[:, ::-1]  # beyond[:, j]: valid genes of rank >= j
        excess = np.empty((n_genomes, k), np.int64)
        excess[:, order] = beyond[:, 1:k + 1]
        last = _last_innovations(innovation, count)
        column_of_last = np.searchsorted(self.innovations, last, side="right") - 1
        cumulative = np.cumsum(self.present, axis=1)
        ref_up_to_last = np.where(column_of_last[:, None] >= 0, cumulative[:, column_of_last.clip(0)].T, 0)
        return excess + (self.count[None, :] - ref_up_to_last)

    def closer_than(self, threshold, coefficient, weight, slot_column, genome, ref, part, matching):
        """Whether ``part + coefficient * W`` (W: ``mean_weight_difference``) is below ``threshold`` for each
        pair (genome[i], ref[i]), ``part`` being its gene-count part.

        The weight differences of the first ``_BOUND_SLOTS`` slots alone, over the same divisor, are a lower
        bound on W (every term is >= 0): it rules out most pairs at a fraction of the cost, and only the others
        get the sum over every slot. It rules a pair out only by a margin far above the rounding of either sum,
        so every answer is the whole sum's.
        """
        open_pairs = np.arange(genome.size)
        if slot_column.shape[1] > _BOUND_SLOTS:
            first = slice(0, _BOUND_SLOTS)
            lower = part + coefficient * self.mean_weight_difference(weight[:, first], slot_column[:, first],
                                                                     genome, ref, matching)
            open_pairs = np.flatnonzero(lower < threshold + _BOUND_MARGIN * (1.0 + lower))
        close = np.zeros(genome.size, bool)
        close[open_pairs] = part[open_pairs] + coefficient * self.mean_weight_difference(
            weight, slot_column, genome[open_pairs], ref[open_pairs], matching[open_pairs]) < threshold
        return close

    def mean_weight_difference(self, weight, slot_column, genome, ref, matching):
        """Mean |weight difference| of the matching genes of the pairs (genome[i], ref[i])."""
        flat = self._flat(slot_column, genome, ref)
        diff = weight.take(genome, axis=0)
        diff -= np.take(self.flat_weight, flat)
        np.abs(diff, out=diff)
        diff *= np.take(self.flat_present, flat)  # 0 unless the gene matches
        return diff.sum(axis=1, dtype=np.float64) / np.maximum(matching, 1)

    def summed_difference(self, weight, enabled, slot_column, genome, ref):
        """Sum over the matching genes of the pairs (genome[i], ref[i]) of |weight difference| + [enabled flags
        differ] (neat-python's connection gene distance; needs ``enabled=True``)."""
        flat = self._flat(slot_column, genome, ref)
        present = np.take(self.flat_present, flat)
        diff = np.abs(weight.take(genome, axis=0).astype(np.float64) - np.take(self.flat_weight, flat))  # as Python
        diff += enabled.take(genome, axis=0) != np.take(self.flat_enabled, flat)
        return (diff * present).sum(axis=1)

    def _flat(self, slot_column, genome, ref):
        """Indices into the flat (k, width + 1) tables of every slot of the pairs (genome[i], ref[i])."""
        flat = slot_column.take(genome, axis=0)
        flat += (ref * (self.innovations.size + 1)).astype(flat.dtype)[:, None]
        return flat


def _last_innovations(innovation: np.ndarray, count: np.ndarray) -> np.ndarray:
    """(R,) innovation of each row's last gene (its ``count`` genes are a prefix), -1 for a row without genes
    (deletions can remove every connection; then the arrays may have no column at all)."""
    last = np.full(count.size, -1, np.int64)
    has = np.flatnonzero(count > 0)
    last[has] = innovation[has, count[has] - 1]
    return last


def _genes(pop: Population, rows=None, by_pair: bool = False):
    """(innovation, valid, weight) of the genomes ``rows`` (all by default), trimmed to the used slots;
    ``by_pair``: each gene's (in, out) pair key instead of its innovation (neat-python matches genes by pair;
    the keys are then not in slot order)."""
    valid = pop.conn_valid if rows is None else pop.conn_valid.take(rows, axis=0)
    used = int(valid.sum(axis=1).max(initial=0))

    def field(name):
        values = getattr(pop, name)[:, :used]
        return values if rows is None else values.take(rows, axis=0)

    ids = pair_keys(field("conn_in"), field("conn_out")) if by_pair else field("conn_innovation")
    return ids, valid[:, :used], field("conn_weight")


def compatibility(a: Population, b: Population, config: NEATConfig) -> np.ndarray:
    """(len(a), len(b)) compatibility distances between every genome of ``a`` and every genome of ``b``.

    ``compatibility_distance = "neat-python"``: neat-python's, genes matched by (in, out) pair (so also where
    one pair holds several innovation numbers, ``innovation_scope = "generation"``), (c2 (E + D) + c3 sum over
    the matching genes of (|weight difference| + [enabled flags differ])) / N, plus its node genes' part
    (``jaxneat.node_distance``)."""
    neat_python = config.compatibility_distance == "neat-python"  # genes match by (in, out) pair
    ref = _Reference(b, enabled=neat_python, by_pair=neat_python)
    innovation, valid, weight = _genes(a, by_pair=neat_python)
    slot_column = ref.columns(innovation, valid)
    distance, matching = ref.gene_distance(innovation, valid, slot_column, config)
    genome, other = np.nonzero(matching > 0)
    c3 = config.compatibility_weight_coefficient
    if not neat_python:
        distance[genome, other] += c3 * ref.mean_weight_difference(weight, slot_column, genome, other,
                                                                   matching[genome, other])
        return distance
    count = valid.sum(axis=1)
    larger = np.maximum(count[genome], ref.count[other])
    divisor = _normaliser(int(larger.max(initial=0)), config)
    enabled = a.conn_enabled[:, :valid.shape[1]]
    distance[genome, other] += c3 * ref.summed_difference(weight, enabled, slot_column, genome, other) / \
        (1 if divisor is None else divisor[larger])
    return distance + node_distance(a, b, config)


def first_within(pop: Population, rows: np.ndarray | None, ref: _Reference, threshold: float,
                 config: NEATConfig) -> np.ndarray:
    """For each genome ``rows[i]`` (every genome if None), the first reference within ``threshold``
    (-1 if none).

    The gene-count part depends only on a genome's set of innovations, so it is computed once per distinct
    set (most children share their parent's); the weight term only for each genome's next candidates
    (gene-count part below the threshold), round after round, so most pairs never need it. A round tries
    twice as many candidates as the last, so a genome with hundreds of candidates needs few rounds and at
    most twice the pairs it needed.
    """
    innovation, valid, weight = _genes(pop, rows)
    slot_column = ref.columns(innovation, valid)
    structure, structure_of = _distinct_gene_sets(innovation, valid)
    pair_structure, pair_ref, pair_part, pair_matching = ref.candidates(
        innovation[structure], valid[structure], slot_column[structure], threshold, config)
    if config.compatibility_weight_coefficient == 0:  # the first candidate of each gene set
        firsts = np.flatnonzero(run_starts(pair_structure))
        first_ref = np.full(structure.size, -1, np.int64)
        first_ref[pair_structure[firsts]] = pair_ref[firsts]
        return first_ref[structure_of]
    found = np.full(valid.shape[0], -1, np.int64)
    # Candidate references of each gene set, in reference order; each genome walks its set's list.
    per_structure = np.bincount(pair_structure, minlength=structure.size)
    first_pair = (np.cumsum(per_structure) - per_structure)[structure_of]
    remaining = per_structure[structure_of]
    done = np.zeros(valid.shape[0], np.int64)
    active = np.flatnonzero(remaining > 0)
    per_round = _FIRST_ROUND_CANDIDATES
    while active.size:
        take = np.minimum(per_round, remaining[active] - done[active])
        genome = np.repeat(active, take)
        pair = first_pair[genome] + done[genome] + group_ranks(take)
        ref_index = pair_ref[pair]
        close = np.flatnonzero(ref.closer_than(threshold, config.compatibility_weight_coefficient, weight,
                                               slot_column, genome, ref_index, pair_part[pair],
                                               pair_matching[pair]))
        firsts = close[run_starts(genome[close])]
        found[genome[firsts]] = ref_index[firsts]
        done[active] += take
        active = active[(found[active] < 0) & (done[active] < remaining[active])]
        per_round *= 2
    return found


def _normaliser(most: int, config: NEATConfig) -> np.ndarray | None:
    """N for each larger gene count 0 .. ``most`` of a pair: the count, and 1 below
    ``compatibility_normalize_min_genes`` (N >= 1); None when N = 1 for every pair (no count reaches it)."""
    if most < config.compatibility_normalize_min_genes:
        return None
    genes = np.arange(most + 1)
    return np.where(genes < max(config.compatibility_normalize_min_genes, 1), 1, genes)


def _below_counts(c2: float, divisor: np.ndarray, threshold: float, top: int) -> np.ndarray:
    """For each divisor N, how many of E + D = 0, 1, ..., top have (E + D) c2 / N below ``threshold``: a
    prefix, as the float64 part never decreases with E + D for c2 >= 0."""
    if c2 == 0:
        return np.full(divisor.shape, top + 1, np.int64)
    below = lambda e: (e.astype(np.float64) * c2) / divisor < threshold  # noqa: E731
    count = np.clip(np.floor(threshold * divisor / c2), 0, top + 1).astype(np.int64)  # the exact count +- 1
    while True:
        fewer = (count > 0) & ~below(count - 1)
        more = (count <= top) & below(count)
        if not (fewer.any() or more.any()):
            return count
        count += more.astype(np.int64) - fewer.astype(np.int64)


def _distinct_gene_sets(innovation: np.ndarray, valid: np.ndarray):
    """Indices of one genome per distinct set of innovations, and each genome's set (index into those).

    Sets are grouped by a 64-bit hash of their innovations and the grouping is then checked exactly
    (np.unique over whole rows in the astronomically unlikely case of a collision).
    """
    keyed = np.where(valid, innovation, -1)
    mixed = (keyed.astype(np.uint64) + np.uint64(1)) * np.uint64(0x9E3779B97F4A7C15)
    mixed ^= mixed >> np.uint64(31)
    mixed *= np.uint64(0xBF58476D1CE4E5B9)
    mixed ^= mixed >> np.uint64(29)
    digest = (mixed * np.uint64(2) + np.arange(keyed.shape[1], dtype=np.uint64)).sum(axis=1)
    _, structure_of = unique(digest)
    first = np.full(structure_of.max(initial=-1) + 1, keyed.shape[0], np.int64)
    np.minimum.at(first, structure_of, np.arange(keyed.shape[0]))
    if not np.array_equal(keyed, keyed[first[structure_of]]):
        _, first, structure_of = np.unique(keyed, axis=0, return_index=True, return_inverse=True)
    return first, structure_of.reshape(-1)


_FIRST_ROUND_CANDIDATES = 4
_BOUND_SLOTS = 8  # slots of the lower bound on the weight term (the first genes: those most genomes share)
# The bound rules a pair out only this far (relative) past the threshold: float64 sums of a few dozen float32
# terms round by less than 1e-14 of their size.
_BOUND_MARGIN = 1e-9
_FOUNDER_BLOCK = 64


@dataclasses.dataclass(frozen=True)
class SpeciesSet:
    """The species of the current generation (k species, in species order)."""

    ids: np.ndarray  # (k,) int64, stable species ids
    created: np.ndarray  # (k,) int64, generation the species was founded
    last_improved: np.ndarray  # (k,) int64, last generation its fitness improved
    best_fitness: np.ndarray  # (k,) float64, best species fitness so far (-inf before the first)
    representatives: Population  # (k,) a random member of each species, for the next speciation
    next_id: int

    @property
    def count(self) -> int:
        return len(self.ids)

    def take(self, index) -> "SpeciesSet":
        return dataclasses.replace(self, ids=self.ids[index], created=self.created[index],
                                   last_improved=self.last_improved[index],
                                   best_fitness=self.best_fitness[index],
                                   representatives=self.representatives.take(index))

    @classmethod
    def empty(cls, template: Population) -> "SpeciesSet":
        none = np.zeros(0, np.int64)
        return cls(none, none, none, np.zeros(0), template.take(none), 0)


def species_champions(score: np.ndarray, member: np.ndarray, count: int) -> np.ndarray:
    """(count,) genome index of the best member of every species (ties: the lowest index); every species
    must have a member."""
    order = np.lexsort((np.arange(score.size), -score, member))
    sizes = np.bincount(member, minlength=count)
    return order[np.cumsum(sizes) - sizes]


def speciate(pop: Population, species: SpeciesSet, threshold: float, config: NEATConfig,
             rng: np.random.Generator, generation: int) -> tuple[np.ndarray, SpeciesSet]:
    """Assign every genome of ``pop`` to a species; returns each genome's species index and the new set.

    ``speciation = "first_within"``: a genome joins the first species whose representative (of the previous
    generation) lies within the threshold; species that receive no member disappear; the representatives of
    the returned set are random members of this generation, for the next call. ``"neat-python"``
    (neat-python 2.0's ``DefaultSpeciesSet.speciate``): every species first takes the genome closest to its
    representative as its new representative (in species order, each genome at most once), so no species
    disappears here; every other genome joins the species with the closest new representative within the
    threshold, or founds a species and represents it. In both, genomes within the threshold of no species
    found new ones in genome order, each one a candidate for the genomes after it.
    """
    k = species.count
    if config.speciation == "neat-python":
        representatives = _closest_genomes(compatibility(species.representatives, pop, config)) if k else \
            np.zeros(0, np.int64)
        # full distances (either distance form): few species
        to_representatives = _distances(pop, representatives, config)
        member = np.where((to_representatives < threshold).any(axis=1), 0, -1)
        member[representatives] = np.arange(k)
        founders, _ = _founders(pop, member, threshold, config, lambda rows, others: _first_true(
            compatibility(pop.take(rows), pop.take(others), config) < threshold))
        candidates = np.concatenate([representatives, founders])
        # the closest of the new representatives and of the founders before the genome, within the threshold
        to_founders = _distances(pop, founders, config)
        to_founders[founders[None, :] > np.arange(pop.size)[:, None]] = np.inf
        distance = np.concatenate([to_representatives, to_founders], axis=1)
        distance[distance >= threshold] = np.inf
        member = np.argmin(distance, axis=1)
        member[candidates] = np.arange(candidates.size)
        if np.isinf(distance[np.arange(pop.size), member]).any():
            raise AssertionError("speciate: a genome that founds no species is within the threshold of none")
        alive, n_new = np.arange(candidates.size), founders.size
        new_representatives = candidates
    else:
        member = np.full(pop.size, -1, np.int64)
        if k:
            member = first_within(pop, None, _Reference(species.representatives), threshold, config)
        founders, joins = _founders(pop, member, threshold, config, lambda rows, others: first_within(
            pop, rows, _Reference(pop, others), threshold, config))
        n_new = founders.size
        member = np.where(member < 0, k + joins, member)  # the first founder within the threshold
        sizes = np.bincount(member, minlength=k + n_new)
        alive = np.flatnonzero(sizes > 0)
        reindex = np.full(sizes.size, -1, np.int64)
        reindex[alive] = np.arange(alive.size)
        member = reindex[member]
        # A random member of each species represents it in the next generation.
        order = np.argsort(member, kind="stable")
        sizes = sizes[alive]
        starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
        new_representatives = order[starts + (rng.random(alive.size) * sizes).astype(np.int64)]

    old = alive[alive < k]
    new = np.arange(n_new, dtype=np.int64)
    result = SpeciesSet(
        ids=np.concatenate([species.ids[old], species.next_id + new]),
        created=np.concatenate([species.created[old], np.full(n_new, generation, np.int64)]),
        last_improved=np.concatenate([species.last_improved[old], np.full(n_new, generation, np.int64)]),
        best_fitness=np.concatenate([species.best_fitness[old], np.full(n_new, -np.inf)]),
        representatives=pop.take(new_representatives),
        next_id=species.next_id + n_new,
    )
    return member, result


def _distances(pop: Population, columns: np.ndarray, config: NEATConfig) -> np.ndarray:
    """(P, len(columns)) distances of every genome to the genomes ``columns`` (of the same population)."""
    return compatibility(pop, pop.take(columns), config) if columns.size else np.zeros((pop.size, 0))


def _closest_genomes(distance: np.ndarray) -> np.ndarray:
    """(k,) for each row of ``distance`` (k, P) in turn, the column (genome) closest to it among those no
    earlier row took (ties: the lowest index)."""
    taken = np.zeros(distance.shape[1], bool)
    chosen = np.empty(distance.shape[0], np.int64)
    for row, d in enumerate(distance):
        chosen[row] = int(np.argmin(np.where(taken, np.inf, d)))
        taken[chosen[row]] = True
    return chosen


def _first_true(mask: np.ndarray) -> np.ndarray:
    """(R,) the first column of each row of ``mask`` (R, M) that is True, -1 for none."""
    return np.where(mask.any(axis=1), np.argmax(mask, axis=1), -1)


def _founders(pop: Population, member: np.ndarray, threshold: float, config: NEATConfig,
              first_of) -> tuple[np.ndarray, np.ndarray]:
    """The genomes that found new species, in genome order: of those without a species (``member`` < 0),
    each that lies within the threshold of no earlier founder (``first_of(rows, others)``: for each genome
    ``rows[i]``, the first of the genomes ``others`` within the threshold of it, -1 for none). Also, for every
    genome (P,), the first founder within the threshold of it, as an index into the founders: its own for a
    founder, -1 for a genome that has a species.

    Resolved in blocks of up to ``_FOUNDER_BLOCK`` candidates: which of the block found a species among
    themselves, then the candidates after the block that lie within the threshold of one of those join the
    first of them and are no candidates any more.
    """
    remaining = np.flatnonzero(member < 0)
    joins = np.full(member.size, -1, np.int64)
    founders = []
    while remaining.size:
        block = remaining[:_FOUNDER_BLOCK]
        candidates = pop.take(block)
        among = compatibility(candidates, candidates, config) < threshold
        founds = np.zeros(block.size, bool)
        for j in range(block.size):
            founds[j] = not np.any(among[j, :j] & founds[:j])
        np.fill_diagonal(among, True)  # a founder joins itself; a genome of the block, its first founder
        first, new_founders = len(founders), block[founds]
        joins[block] = first + (np.cumsum(founds) - 1)[_first_true(among & founds[None, :])]
        founders.extend(new_founders)
        remaining = remaining[block.size:]
        if remaining.size:
            found = first_of(remaining, new_founders)
            joins[remaining[found >= 0]] = first + found[found >= 0]
            remaining = remaining[found < 0]
    return np.array(founders, np.int64), joins

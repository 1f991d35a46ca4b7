"""Crossover aligned by innovation number (Stanley & Miikkulainen 2002, section 3.2), vectorised.

Matching genes are inherited at random from either parent; disjoint and excess genes come from the fitter
parent, or from both parents when their fitness is equal. A gene disabled in either parent is disabled in the
child with probability ``crossover_disable_prob`` (0.75 in the paper), else enabled; with
``crossover_enabled_rule = "neat-python"`` only matching genes follow a rule, neat-python's: the flag of either
parent at random, then disabled with that probability if either parent's is. Matching node genes take their
attributes (bias, response, activation) from either parent at random.

The union of two feed-forward parents' genes can close a cycle. Such a child keeps the fitter parent's
structure (every gene of it, matching genes still mixed) and the event is counted in
``counts["crossover_cycles"]``: a feed-forward child never holds a cycle. Recurrent configs
(``feed_forward = false``) allow cycles, so there the union is always kept.
"""

from __future__ import annotations

import numpy as np

from jaxneat.arrays import lookup
from jaxneat.config import NEATConfig
from jaxneat.genome import FIELD_DTYPES, NODE_FIELDS, Population
from jaxneat.graph import has_cycle, node_slots
from jaxneat.mutation import make_room, sort_genes


def crossover(children: Population, rows: np.ndarray, parents: Population, other: np.ndarray,
              union: np.ndarray, config: NEATConfig, rng: np.random.Generator,
              counts: dict) -> Population:
    """Cross the children ``rows`` (copies of their fitter parents) with the parents ``other`` (indices into
    ``parents``), in place; ``union[i]`` marks equally fit pairs, whose child also inherits the disjoint and
    excess genes of ``other[i]``. Returns ``children`` (a new, larger population if capacities grew)."""
    child_row, slot = np.nonzero(children.conn_valid.take(rows, axis=0))
    target = rows[child_row]
    innovation = children.conn_innovation[target, slot]
    parent_row = other[child_row]
    parent_slot, found = lookup(parents.conn_innovation, parents.conn_valid, innovation, parent_row)
    # Matching genes: weight from either parent; disabled in either -> disabled with crossover_disable_prob.
    weight = children.conn_weight[target, slot]
    enabled = children.conn_enabled[target, slot]
    match = np.flatnonzero(found)
    from_other = match[rng.random(match.size) < 0.5]
    weight[from_other] = parents.conn_weight[parent_row[from_other], parent_slot[from_other]]
    other_enabled = parents.conn_enabled[parent_row[match], parent_slot[match]]
    if config.crossover_enabled_rule == "neat-python":  # only matching genes, and only ever disabled
        either_disabled = ~enabled[match] | ~other_enabled
        inherited = np.where(rng.random(match.size) < 0.5, other_enabled, enabled[match])
        enabled[match] = inherited & ~(either_disabled & (rng.random(match.size) < config.crossover_disable_prob))
    else:
        disabled = ~enabled
        disabled[match] |= ~other_enabled
        relapse = np.flatnonzero(disabled)
        enabled[relapse] = rng.random(relapse.size) >= config.crossover_disable_prob
    children.conn_weight[target, slot] = weight
    children.conn_enabled[target, slot] = enabled

    if _node_genes_vary(config):
        child_row, slot = np.nonzero(children.node_valid.take(rows, axis=0))
        node_id = children.node_id[rows[child_row], slot]
        parent_row = other[child_row]
        parent_slot, found = lookup(parents.node_id, parents.node_valid, node_id, parent_row)
        take = np.flatnonzero(found)
        take = take[rng.random(take.size) < 0.5]
        for name in ("node_activation", "node_bias", "node_response"):
            getattr(children, name)[rows[child_row[take]], slot[take]] = \
                getattr(parents, name)[parent_row[take], parent_slot[take]]

    if union.any():
        both_rows = np.flatnonzero(union)
        children = _inherit_both(children, rows[both_rows], parents.take(other[both_rows]), config, rng, counts)
    return children


def _node_genes_vary(config: NEATConfig) -> bool:
    """Whether two genomes' genes for the same node can differ (bias, response or activation evolve)."""
    return any(getattr(config, f"{gene}_init_stdev") > 0 or getattr(config, f"{gene}_mutate_rate") > 0
               or getattr(config, f"{gene}_replace_rate") > 0 for gene in ("bias", "response")) \
        or (config.activation_mutate_rate > 0 and len(config.activation_options) > 1)


def _inherit_both(child: Population, genomes: np.ndarray, other: Population, config: NEATConfig,
                  rng: np.random.Generator, counts: dict) -> Population:
    """Add the unmatched genes of ``other`` (one parent per child) to the children ``genomes``."""
    _, known = lookup(child.conn_innovation[genomes], child.conn_valid[genomes], other.conn_innovation)
    extra = other.conn_valid & ~known
    keep = np.flatnonzero(extra.any(axis=1))
    if keep.size == 0:
        return child
    genomes, extra, other = genomes[keep], extra[keep], other.take(keep)
    _, node_known = node_slots(child.node_id[genomes], child.node_valid[genomes], other.node_id)
    extra_nodes = other.node_valid & ~node_known
    extra_enabled = other.conn_enabled & extra
    if config.crossover_enabled_rule == "paper":  # a disabled extra gene is enabled again with 1 - that
        relapse = extra & ~extra_enabled
        extra_enabled |= relapse & (rng.random(extra.shape) >= config.crossover_disable_prob)
    # Work on the used slots only: the children's valid prefix and the other parent's slots up to its last
    # unmatched gene.
    width = {"node": (int(child.node_count[genomes].max()), _used_width(extra_nodes)),
             "conn": (int(child.conn_count[genomes].max()), _used_width(extra))}
    mask = {"node": extra_nodes, "conn": extra}

    def joined(name):
        kind = "node" if name in NODE_FIELDS else "conn"
        mine_width, their_width = width[kind]
        theirs = extra_enabled if name == "conn_enabled" else getattr(other, name)
        if name in ("node_valid", "conn_valid"):
            theirs = mask[kind]
        theirs = np.where(mask[kind], theirs, 0).astype(FIELD_DTYPES[name])
        return np.concatenate([getattr(child, name)[genomes, :mine_width], theirs[:, :their_width]], axis=1)

    both = Population(**{name: joined(name) for name in FIELD_DTYPES})
    sort_genes(both, np.arange(genomes.size))
    both = both.with_capacity(int(both.node_count.max()), int(both.conn_count.max()))

    if config.feed_forward:
        in_slot, _ = node_slots(both.node_id, both.node_valid, both.conn_in)
        out_slot, _ = node_slots(both.node_id, both.node_valid, both.conn_out)
        cyclic = has_cycle(both.node_capacity, in_slot, out_slot, both.conn_valid)
    else:
        cyclic = np.zeros(genomes.size, bool)
    counts["crossover_cycles"] = counts.get("crossover_cycles", 0) + int(cyclic.sum())
    ok = np.flatnonzero(~cyclic)
    if ok.size == 0:
        return child
    child, fits = make_room(child, both.node_count[ok], both.conn_count[ok], config, counts)
    ok = ok[fits]
    if ok.size == 0:
        return child
    both = both.take(ok).with_capacity(child.node_capacity, child.conn_capacity)
    for name in FIELD_DTYPES:
        getattr(child, name)[genomes[ok]] = getattr(both, name)
    return child


def _used_width(mask: np.ndarray) -> int:
    """1 + the last column holding a True in any row (0 if none)."""
    columns = np.flatnonzero(mask.any(axis=0))
    return int(columns[-1]) + 1 if columns.size else 0

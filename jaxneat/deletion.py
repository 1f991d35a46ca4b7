"""Deletion mutations (neat-python's ``node_delete_prob`` and ``conn_delete_prob``; the NEAT paper has none), as
masked array operations over a whole population.

- Delete node: a hidden node drawn uniformly among the genome's hidden nodes is removed, with every connection
  gene into or out of it (enabled or not). Inputs, the bias node and outputs are never deleted; a genome
  without hidden nodes is left as it is.
- Delete connection: a connection gene drawn uniformly among all of the genome's (enabled or not) is removed;
  a node it leaves unconnected stays (as in neat-python).

Removing genes keeps every layout invariant of ``jaxneat.genome``: the remaining slots move up in their order
(valid prefix, nodes sorted by id, connections by innovation), the freed slots are zeroed, and a feed-forward
genome stays acyclic. Both functions modify the population in place and return it.
"""

from __future__ import annotations

import numpy as np

from jaxneat.config import NEATConfig
from jaxneat.genome import CONN_FIELDS, NODE_FIELDS, Population


def delete_nodes(pop: Population, selected: np.ndarray, config: NEATConfig, rng: np.random.Generator,
                 counts: dict) -> Population:
    """Delete one random hidden node, and its connections, from every selected genome that has one."""
    genomes = np.flatnonzero(selected)
    # Hidden nodes follow the fixed ones in the valid prefix: slots n_fixed .. node_count - 1.
    hidden = pop.node_valid[genomes].sum(axis=1) - config.num_fixed_nodes
    genomes, hidden = genomes[hidden > 0], hidden[hidden > 0]
    if genomes.size == 0:
        return pop
    rows = np.arange(genomes.size)
    slot = config.num_fixed_nodes + (rng.random(genomes.size) * hidden).astype(np.int64)
    node = pop.node_id[genomes, slot][:, None]
    node_keep = pop.node_valid[genomes]
    node_keep[rows, slot] = False
    conn_keep = pop.conn_valid[genomes] & (pop.conn_in[genomes] != node) & (pop.conn_out[genomes] != node)
    _compact(pop, genomes, node_keep, NODE_FIELDS)
    _compact(pop, genomes, conn_keep, CONN_FIELDS)
    counts["node_deleted"] = counts.get("node_deleted", 0) + int(genomes.size)
    return pop


def delete_connections(pop: Population, selected: np.ndarray, rng: np.random.Generator, counts: dict) -> Population:
    """Delete one random connection gene from every selected genome that has one."""
    genomes = np.flatnonzero(selected)
    genes = pop.conn_valid[genomes].sum(axis=1)
    genomes, genes = genomes[genes > 0], genes[genes > 0]
    if genomes.size == 0:
        return pop
    keep = pop.conn_valid[genomes]
    keep[np.arange(genomes.size), (rng.random(genomes.size) * genes).astype(np.int64)] = False  # valid prefix
    _compact(pop, genomes, keep, CONN_FIELDS)
    counts["conn_deleted"] = counts.get("conn_deleted", 0) + int(genomes.size)
    return pop


def _compact(pop: Population, genomes: np.ndarray, keep: np.ndarray, fields: tuple[str, ...]) -> None:
    """Keep the slots ``keep`` (R, M) of the rows ``genomes``, moved up in their order; the rest are emptied."""
    order = np.argsort(~keep, axis=1, kind="stable")
    emptied = np.arange(keep.shape[1]) >= keep.sum(axis=1)[:, None]
    for name in fields:
        values = np.take_along_axis(getattr(pop, name)[genomes], order, axis=1)
        values[emptied] = 0
        getattr(pop, name)[genomes] = values

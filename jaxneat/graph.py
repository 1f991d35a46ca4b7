"""Vectorised graph queries over padded genomes: node-slot lookup, reachability, cycles, depth (longest paths).

Every function works on a stack of R genomes at once (leading axis R), so the host never loops over genomes.
"""

from __future__ import annotations

import numpy as np

from jaxneat.arrays import lookup


def node_slots(node_id: np.ndarray, node_valid: np.ndarray, ids: np.ndarray):
    """Node slot of each node id in ``ids`` (R, M) within its genome, and whether the genome has that node."""
    return lookup(node_id, node_valid, ids)


def adjacency(num_slots: int, in_slot: np.ndarray, out_slot: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(R, N, N) boolean adjacency: ``[r, i, j]`` when genome r has a masked connection from slot i to j."""
    rows, cols = np.nonzero(mask)
    adj = np.zeros((mask.shape[0], num_slots, num_slots), bool)
    adj[rows, in_slot[rows, cols], out_slot[rows, cols]] = True
    return adj


def reachability(adj: np.ndarray) -> np.ndarray:
    """Transitive closure by repeated squaring: ``[r, i, j]`` when a path of length >= 1 leads from i to j."""
    reach = adj.astype(np.float32)
    for _ in range(max(1, int(np.ceil(np.log2(max(adj.shape[-1], 2)))))):
        new = np.minimum(reach + reach @ reach, 1.0)
        if np.array_equal(new, reach):
            break
        reach = new
    return reach > 0


def has_cycle(num_slots: int, in_slot: np.ndarray, out_slot: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(R,) whether the masked connections of each genome contain a directed cycle.

    Kahn's peeling on the edge list of all genomes at once: an edge whose source has no remaining incoming
    edge is removed, pass after pass; the edges left lie on or after a cycle. Each pass costs O(edges), not
    O(R N^2), and there are at most depth + 1 passes.
    """
    rows, cols = np.nonzero(mask)
    src = rows * num_slots + in_slot[rows, cols]
    dst = rows * num_slots + out_slot[rows, cols]
    for _ in range(num_slots + 1):
        fed = np.bincount(dst, minlength=mask.shape[0] * num_slots)
        keep = fed[src] > 0
        if keep.all():
            break
        rows, src, dst = rows[keep], src[keep], dst[keep]
    return np.bincount(rows, minlength=mask.shape[0]) > 0


def longest_paths(base: np.ndarray, src: np.ndarray, dst: np.ndarray, genome_of_edge: np.ndarray) -> np.ndarray:
    """Depth (P, N) of every node of P DAGs: the larger of ``base`` (P, N) and 1 + the depth of its deepest
    predecessor along the edges ``src -> dst`` (flat indices p * N + slot; ``genome_of_edge`` is p).

    Kahn's peeling, a round per depth: the edges out of the nodes whose depth is final are resolved and
    removed, and a node whose last incoming edge is removed is final. Each edge is handled once (most leave
    in the first round: in NEAT networks most connections come from the inputs). A round that finds no
    edge to remove while some are left names the cyclic genomes: the edges left lie on or after a cycle.
    """
    P, N = base.shape
    depth = base.astype(np.int64).ravel()
    pending = np.bincount(dst, minlength=P * N)  # incoming edges not yet removed
    final = pending == 0
    while src.size:
        out = final[src]
        if not out.any():
            cyclic = np.unique(genome_of_edge)
            raise ValueError(f"genome {cyclic[0]}: the enabled connections contain a cycle (a feed-forward "
                             f"network must be a DAG); cyclic genomes: {cyclic.tolist()}")
        removed_src, removed_dst = src[out], dst[out]
        np.maximum.at(depth, removed_dst, depth[removed_src] + 1)
        np.subtract.at(pending, removed_dst, 1)
        final[removed_dst] = pending[removed_dst] == 0
        kept = ~out
        src, dst, genome_of_edge = src[kept], dst[kept], genome_of_edge[kept]
    return depth.reshape(P, N)


def shortest_paths(sources: np.ndarray, src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Edges (shortest path length) from the ``sources`` (P, N) to every node of P graphs that may have cycles
    (edges ``src -> dst`` as flat indices p * N + slot); 1 for a node no source reaches."""
    P, N = sources.shape
    unreached = N + 1
    depth = np.where(sources.ravel(), 0, unreached)
    for _ in range(N):
        new = depth.copy()
        np.minimum.at(new, dst, depth[src] + 1)
        if np.array_equal(new, depth):
            break
        depth = new
    return np.where(depth == unreached, 1, depth).reshape(P, N)

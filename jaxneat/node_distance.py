"""The node genes' part of neat-python's compatibility distance (``compatibility_distance = "neat-python"``).

neat-python 2.0 compares two genomes' node genes, their output and hidden nodes matched by node id, as
(c3 * sum over the matching nodes of (|bias difference| + |response difference| + [activations differ])
+ c2 * non-matching nodes) / the larger genome's node count, and adds this to the connection genes' part
(``jaxneat.species.compatibility``).
"""

from __future__ import annotations

import numpy as np

from jaxneat.arrays import unique, used_width
from jaxneat.config import NEATConfig
from jaxneat.genome import Population


def node_distance(a: Population, b: Population, config: NEATConfig) -> np.ndarray:
    """(len(a), len(b)) the node genes' part of neat-python's distance between every genome of ``a`` and of ``b``.

    ``b``'s nodes are laid out in one column per node id (plus an empty column for ids it lacks), so every
    slot of ``a`` finds its match in every genome of ``b`` with one gather.
    """
    held_a, held_b = a.computed_nodes(), b.computed_nodes()  # the node genes neat-python's genomes hold
    used = used_width(held_a)  # a's slots past it hold no node
    held_a = held_a[:, :used]
    ids = unique(b.node_id[held_b])[0]
    width = ids.size + 1
    rows, slots = np.nonzero(held_b)
    place = rows * width + np.searchsorted(ids, b.node_id[rows, slots])
    tables = {}
    for name, dtype in (("present", bool), ("bias", np.float64), ("response", np.float64), ("activation", np.int64)):
        tables[name] = np.zeros(b.size * width, dtype)
        tables[name][place] = True if name == "present" else getattr(b, f"node_{name}")[rows, slots]
    node_id = a.node_id[:, :used]
    column = np.minimum(np.searchsorted(ids, node_id), max(ids.size - 1, 0))
    found = held_a & (ids[column] == node_id) if ids.size else np.zeros_like(held_a)
    column = np.where(found, column, ids.size)  # (Pa, S), the empty column for ids b lacks
    flat = np.arange(b.size)[:, None, None] * width + column[None]  # (Pb, Pa, S)
    matched = np.take(tables["present"], flat) & held_a[None]
    difference = np.abs(np.take(tables["bias"], flat) - a.node_bias[None, :, :used])
    difference += np.abs(np.take(tables["response"], flat) - a.node_response[None, :, :used])
    difference += np.take(tables["activation"], flat) != a.node_activation[None, :, :used]
    summed = np.where(matched, difference, 0.0).sum(axis=2).T
    matching = matched.sum(axis=2).T
    count_a, count_b = held_a.sum(axis=1), held_b.sum(axis=1)
    disjoint = count_a[:, None] + count_b[None, :] - 2 * matching
    larger = np.maximum(np.maximum(count_a[:, None], count_b[None, :]), 1)
    return (config.compatibility_weight_coefficient * summed
            + config.compatibility_disjoint_coefficient * disjoint) / larger

"""Historical markings (Stanley & Miikkulainen 2002, section 3.2): global innovation numbers and node ids.

The record is kept for the whole run, which is a superset of the paper's per-generation list: the same
(in, out) connection always gets the same innovation number, and splitting the same connection always gives
the same new node id, whether the mutations happen in one generation or in different ones. So one innovation
number always names one (in, out) pair, and crossover never produces two genes for the same pair. (A genome
that splits a connection whose split node it already holds, after re-enabling it, gets a fresh node id.)
With ``node_add_new_ids`` (neat-python's rule) every split gets a fresh node id, and so new genes.

``innovation_scope = "generation"`` keeps the paper's list (and neat-python's) instead: a pair first created in an
earlier generation gets a new number when it is created again (after a deletion, or in another lineage), so
one (in, out) pair may hold several numbers in a population; within a generation the same pair still gets
one number.

All lookups and insertions are vectorised over the structural mutations of a whole generation.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from jaxneat.arrays import unique


def pair_keys(conn_in: np.ndarray, conn_out: np.ndarray) -> np.ndarray:
    return (np.asarray(conn_in, np.int64) << 32) | np.asarray(conn_out, np.int64)


@dataclasses.dataclass(frozen=True)
class InnovationRecord:
    pair_keys: np.ndarray  # (R,) int64, sorted: in << 32 | out of every connection ever created
    pair_innovations: np.ndarray  # (R,) int32, innovation number of that pair
    split_innovations: np.ndarray  # (S,) int32, sorted: innovation of every connection ever split
    split_nodes: np.ndarray  # (S,) int32, node id created by that split
    next_innovation: int
    next_node_id: int
    generation_first: int = 0  # innovation_scope = "generation": numbers below it are earlier generations'

    @classmethod
    def from_population(cls, population, next_node_id: int) -> "InnovationRecord":
        """The record of the connections present in a population (e.g. the initial minimal genomes)."""
        valid = population.conn_valid
        keys, first = np.unique(pair_keys(population.conn_in[valid], population.conn_out[valid]),
                                return_index=True)
        innovations = population.conn_innovation[valid][first].astype(np.int32)
        return cls(keys, innovations, np.zeros(0, np.int32), np.zeros(0, np.int32),
                   int(innovations.max(initial=-1)) + 1, int(next_node_id))

    def new_generation(self) -> "InnovationRecord":
        """The record at the start of a generation's mutations, for ``innovation_scope = "generation"``:
        the pairs created so far get new numbers when they are created again."""
        return dataclasses.replace(self, generation_first=self.next_innovation)

    def connections(self, conn_in: np.ndarray, conn_out: np.ndarray, per_generation: bool = False):
        """Innovation numbers of the connections (in, out) and the updated record.

        Pairs seen before keep their number (``per_generation``: only those numbered since
        ``new_generation``); new pairs get consecutive new numbers, the same pair within the call getting
        the same number.
        """
        keys = pair_keys(conn_in, conn_out)
        found, innovations = _lookup(self.pair_keys, self.pair_innovations, keys)
        if per_generation:
            found &= innovations >= self.generation_first
        new_keys, inverse = unique(keys[~found])
        new_innovations = (self.next_innovation + np.arange(new_keys.size)).astype(np.int32)
        innovations[~found] = new_innovations[inverse]
        record = self._insert("pair_keys", "pair_innovations", new_keys, new_innovations,
                              next_innovation=self.next_innovation + new_keys.size)
        return innovations, record

    def split_node_ids(self, split_innovations: np.ndarray):
        """Node id created by splitting each connection (given by innovation) and the updated record."""
        split_innovations = np.asarray(split_innovations, np.int32)
        found, nodes = _lookup(self.split_innovations, self.split_nodes, split_innovations)
        new_keys, inverse = unique(split_innovations[~found])
        new_nodes = (self.next_node_id + np.arange(new_keys.size)).astype(np.int32)
        nodes[~found] = new_nodes[inverse]
        record = self._insert("split_innovations", "split_nodes", new_keys, new_nodes,
                              next_node_id=self.next_node_id + new_keys.size)
        return nodes, record

    def fresh_node_ids(self, count: int):
        """``count`` new node ids that no split record refers to, and the updated record."""
        ids = (self.next_node_id + np.arange(count)).astype(np.int32)
        return ids, dataclasses.replace(self, next_node_id=self.next_node_id + count)

    def _insert(self, key_field, value_field, new_keys, new_values, **counters) -> "InnovationRecord":
        """The record with ``new_keys`` (sorted, distinct) mapped to ``new_values``: keys it holds get the new
        value (a pair numbered anew in a later generation), the others are inserted."""
        keys, values = getattr(self, key_field), getattr(self, value_field)
        if new_keys.size:
            held, _ = _lookup(keys, values, new_keys)
            if held.any():
                values = values.copy()
                values[np.searchsorted(keys, new_keys[held])] = new_values[held]
                new_keys, new_values = new_keys[~held], new_values[~held]
            at = np.searchsorted(keys, new_keys)
            keys = np.insert(keys, at, new_keys)
            values = np.insert(values, at, new_values)
        return dataclasses.replace(self, **{key_field: keys, value_field: values}, **counters)

    def to_arrays(self) -> dict[str, np.ndarray]:
        return {"pair_keys": self.pair_keys, "pair_innovations": self.pair_innovations,
                "split_innovations": self.split_innovations, "split_nodes": self.split_nodes,
                "counters": np.array([self.next_innovation, self.next_node_id, self.generation_first], np.int64)}

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray]) -> "InnovationRecord":
        counters = [int(v) for v in arrays["counters"]]  # files before innovation_scope hold two
        return cls(arrays["pair_keys"].astype(np.int64), arrays["pair_innovations"].astype(np.int32),
                   arrays["split_innovations"].astype(np.int32), arrays["split_nodes"].astype(np.int32),
                   *counters[:3])

    def __eq__(self, other) -> bool:
        if not isinstance(other, InnovationRecord):
            return NotImplemented
        return all(np.array_equal(a, b) for a, b in zip(self.to_arrays().values(), other.to_arrays().values()))


def _lookup(sorted_keys: np.ndarray, values: np.ndarray, queries: np.ndarray):
    """(found, value) of each query in a sorted key array (value 0 where not found), values as int32."""
    if sorted_keys.size == 0:
        return np.zeros(queries.shape, bool), np.zeros(queries.shape, np.int32)
    pos = np.minimum(np.searchsorted(sorted_keys, queries), sorted_keys.size - 1)
    found = sorted_keys[pos] == queries
    return found, np.where(found, values[pos], 0).astype(np.int32)

"""The padded array layout of a NEAT population (host side, NumPy).

A population of P genomes is a set of arrays with a leading genome axis: node genes in (P, N) arrays and
connection genes in (P, C) arrays, N and C being the current capacities. Empty slots are marked by the
``*_valid`` masks (never by NaN sentinels). Genes follow Stanley & Miikkulainen (2002): a connection gene has
an in node, an out node, a weight, an enabled flag and a global innovation number.

Conventions every module relies on:
- Node ids are global integers. Inputs are 0 .. I-1, the bias node (if the config uses one) is I, outputs
  follow, then hidden nodes get fresh ids from the innovation record.
- Node slots 0 .. n_fixed-1 hold the fixed nodes (inputs, bias, outputs) in id order in every genome; hidden
  nodes follow. Valid slots form a prefix (all valid slots come before all empty slots) in both the node and
  the connection arrays.
- Valid connections of a genome are sorted by innovation number, and no genome holds two valid connections
  with the same (in, out) pair.

Further invariants the evolution code (mutation, crossover) maintains and ``validate`` checks:
- Valid node slots are sorted by node id (hidden ids are larger than fixed ids, so this only orders the
  hidden nodes).
- All valid connections of a genome, enabled or not, form a DAG, so enabling any gene keeps the network
  feed-forward (unless the population is recurrent: ``validate(pop, feed_forward=False)``).
- The same innovation number means the same (in, out) pair in every genome.
- Empty slots hold zeros (False, 0, 0.0).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from jaxneat.graph import has_cycle, node_slots
from jaxneat.innovation import pair_keys

NODE_INPUT, NODE_BIAS, NODE_HIDDEN, NODE_OUTPUT = 0, 1, 2, 3

NODE_FIELDS = ("node_id", "node_kind", "node_activation", "node_bias", "node_response", "node_valid")
CONN_FIELDS = ("conn_in", "conn_out", "conn_weight", "conn_enabled", "conn_innovation", "conn_valid")

FIELD_DTYPES = {
    "node_id": np.int32,
    "node_kind": np.int8,
    "node_activation": np.int8,
    "node_bias": np.float32,
    "node_response": np.float32,
    "node_valid": np.bool_,
    "conn_in": np.int32,
    "conn_out": np.int32,
    "conn_weight": np.float32,
    "conn_enabled": np.bool_,
    "conn_innovation": np.int32,
    "conn_valid": np.bool_,
}


@dataclasses.dataclass
class Population:
    """Padded node and connection genes of P genomes (see the module docstring for the conventions)."""

    node_id: np.ndarray  # (P, N) int32, global node id
    node_kind: np.ndarray  # (P, N) int8, NODE_INPUT / NODE_BIAS / NODE_HIDDEN / NODE_OUTPUT
    node_activation: np.ndarray  # (P, N) int8, index into jaxneat.activations.ACTIVATIONS
    node_bias: np.ndarray  # (P, N) float32, added to the node's weighted input sum
    node_response: np.ndarray  # (P, N) float32, multiplies the weighted sum (neat-python's "response")
    node_valid: np.ndarray  # (P, N) bool
    conn_in: np.ndarray  # (P, C) int32, node id
    conn_out: np.ndarray  # (P, C) int32, node id
    conn_weight: np.ndarray  # (P, C) float32
    conn_enabled: np.ndarray  # (P, C) bool
    conn_innovation: np.ndarray  # (P, C) int32
    conn_valid: np.ndarray  # (P, C) bool

    @property
    def size(self) -> int:
        return self.node_id.shape[0]

    @property
    def node_capacity(self) -> int:
        return self.node_id.shape[1]

    @property
    def conn_capacity(self) -> int:
        return self.conn_in.shape[1]

    def arrays(self) -> dict[str, np.ndarray]:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    @classmethod
    def empty(cls, size: int, node_capacity: int, conn_capacity: int) -> "Population":
        shapes = {name: (size, node_capacity) for name in NODE_FIELDS}
        shapes.update({name: (size, conn_capacity) for name in CONN_FIELDS})
        return cls(**{name: np.zeros(shapes[name], FIELD_DTYPES[name]) for name in FIELD_DTYPES})

    @property
    def node_count(self) -> np.ndarray:
        """(P,) number of valid node genes of each genome."""
        return self.node_valid.sum(axis=1)

    @property
    def conn_count(self) -> np.ndarray:
        """(P,) number of valid connection genes of each genome."""
        return self.conn_valid.sum(axis=1)

    def hidden_count(self) -> np.ndarray:
        return (self.node_valid & (self.node_kind == NODE_HIDDEN)).sum(axis=1)

    def computed_nodes(self) -> np.ndarray:
        """(P, N) the valid hidden and output nodes: those with a computed value (and with a bias, response and
        activation of their own)."""
        return self.node_valid & ((self.node_kind == NODE_HIDDEN) | (self.node_kind == NODE_OUTPUT))

    def enabled_count(self) -> np.ndarray:
        return (self.conn_valid & self.conn_enabled).sum(axis=1)

    def take(self, index) -> "Population":
        """The genomes at ``index`` (an integer array), as a new population (copies)."""
        index = np.asarray(index)
        if index.dtype == np.bool_:
            index = np.flatnonzero(index)
        # ndarray.take along the genome axis: several times faster than fancy indexing for row gathers
        return Population(**{name: value.take(index, axis=0) for name, value in self.arrays().items()})

    def copy(self) -> "Population":
        return Population(**{name: value.copy() for name, value in self.arrays().items()})

    def with_capacity(self, node_capacity: int, conn_capacity: int) -> "Population":
        """The same genomes padded (or trimmed, if every genome fits) to the given capacities."""
        if node_capacity < self.node_count.max(initial=0) or conn_capacity < self.conn_count.max(initial=0):
            raise ValueError(f"capacities ({node_capacity}, {conn_capacity}) are smaller than the largest "
                             f"genome ({self.node_count.max()}, {self.conn_count.max()})")
        out = Population.empty(self.size, node_capacity, conn_capacity)
        n, c = min(node_capacity, self.node_capacity), min(conn_capacity, self.conn_capacity)
        for name in NODE_FIELDS:
            getattr(out, name)[:, :n] = getattr(self, name)[:, :n]
        for name in CONN_FIELDS:
            getattr(out, name)[:, :c] = getattr(self, name)[:, :c]
        return out

    def genome(self, index: int, fitness: float | None = None) -> "Genome":
        """Genome ``index`` without padding."""
        n, c = int(self.node_count[index]), int(self.conn_count[index])
        values = {name: getattr(self, name)[index, :n].copy() for name in NODE_FIELDS if name != "node_valid"}
        values.update({name: getattr(self, name)[index, :c].copy() for name in CONN_FIELDS
                       if name != "conn_valid"})
        return Genome(**values, fitness=fitness)

    @classmethod
    def from_genomes(cls, genomes, node_capacity: int | None = None,
                     conn_capacity: int | None = None) -> "Population":
        """Pad genomes into a population (default capacities: the next power of two that fits all)."""
        genomes = list(genomes)
        n_max = max(g.num_nodes for g in genomes)
        c_max = max(g.num_connections for g in genomes)
        out = cls.empty(len(genomes), node_capacity or next_pow2(n_max), conn_capacity or next_pow2(c_max))
        if out.node_capacity < n_max or out.conn_capacity < c_max:
            raise ValueError(f"genomes need capacities ({n_max}, {c_max}), got "
                             f"({out.node_capacity}, {out.conn_capacity})")
        for row, g in enumerate(genomes):
            for name in NODE_FIELDS[:-1]:
                getattr(out, name)[row, :g.num_nodes] = getattr(g, name)
            for name in CONN_FIELDS[:-1]:
                getattr(out, name)[row, :g.num_connections] = getattr(g, name)
            out.node_valid[row, :g.num_nodes] = True
            out.conn_valid[row, :g.num_connections] = True
        return out


@dataclasses.dataclass(frozen=True)
class Genome:
    """One genome without padding: node genes sorted by id, connection genes sorted by innovation."""

    node_id: np.ndarray
    node_kind: np.ndarray
    node_activation: np.ndarray
    node_bias: np.ndarray
    node_response: np.ndarray
    conn_in: np.ndarray
    conn_out: np.ndarray
    conn_weight: np.ndarray
    conn_enabled: np.ndarray
    conn_innovation: np.ndarray
    fitness: float | None = None

    @property
    def num_nodes(self) -> int:
        return len(self.node_id)

    @property
    def num_connections(self) -> int:
        return len(self.conn_in)

    @property
    def num_hidden(self) -> int:
        return int(np.sum(self.node_kind == NODE_HIDDEN))

    @property
    def num_enabled(self) -> int:
        return int(np.sum(self.conn_enabled))

    def __eq__(self, other) -> bool:
        if not isinstance(other, Genome):
            return NotImplemented
        return self.fitness == other.fitness and all(
            np.array_equal(getattr(self, f.name), getattr(other, f.name))
            for f in dataclasses.fields(self) if f.name != "fitness")


def next_pow2(n: int) -> int:
    """The smallest power of two >= n (1 for n <= 1): the capacity buckets."""
    return 1 << max(0, int(n) - 1).bit_length()


def capacity_for(needed: int, reserved: int | None = None) -> int:
    """Slots for ``needed`` genes: ``reserved`` (e.g. a run's capacity) when they fit in it, else the next power
    of two that holds them (the bucket a run's capacities grow to; the default without a reservation). Genomes
    compiled at their run's capacities all have one shape, so a jitted function of them compiles once."""
    return int(reserved) if reserved and needed <= reserved else next_pow2(needed)


def concatenate(populations) -> Population:
    """Stack populations along the genome axis, padded to the largest capacities (e.g. to evaluate several
    independent runs in one call; split the fitness back by the sizes)."""
    populations = list(populations)
    n = max(p.node_capacity for p in populations)
    c = max(p.conn_capacity for p in populations)
    padded = [p if (p.node_capacity, p.conn_capacity) == (n, c) else p.with_capacity(n, c) for p in populations]
    return Population(**{name: np.concatenate([getattr(p, name) for p in padded]) for name in FIELD_DTYPES})


def minimal_population(size: int, num_inputs: int, num_outputs: int, bias_node: bool,
                       node_capacity: int, conn_capacity: int) -> Population:
    """``size`` copies of the minimal fully connected genome (every input and the bias node feeding every
    output, innovation numbers 0.. in (in, out) order), weights 0, biases 0, responses 1, activation 0."""
    n_src = num_inputs + int(bias_node)
    n_fixed = n_src + num_outputs
    pop = Population.empty(size, node_capacity, conn_capacity)
    pop.node_id[:, :n_fixed] = np.arange(n_fixed)
    pop.node_kind[:, :num_inputs] = NODE_INPUT
    pop.node_kind[:, num_inputs:n_src] = NODE_BIAS
    pop.node_kind[:, n_src:n_fixed] = NODE_OUTPUT
    pop.node_response[:, :n_fixed] = 1.0
    pop.node_valid[:, :n_fixed] = True
    src, dst = np.meshgrid(np.arange(n_src), np.arange(n_src, n_fixed), indexing="ij")
    n_conns = src.size
    pop.conn_in[:, :n_conns] = src.ravel()
    pop.conn_out[:, :n_conns] = dst.ravel()
    pop.conn_enabled[:, :n_conns] = True
    pop.conn_innovation[:, :n_conns] = np.arange(n_conns)
    pop.conn_valid[:, :n_conns] = True
    return pop


def validate(pop: Population, feed_forward: bool = True, one_number_per_pair: bool = True) -> None:
    """Raise ``ValueError`` naming the genome if any layout convention or invariant is violated; cycles are
    allowed only when ``feed_forward`` is false (a recurrent population), and one (in, out) pair may hold
    several innovation numbers across the population only when ``one_number_per_pair`` is false
    (``innovation_scope = "generation"``)."""
    def fail(mask, what):
        bad = np.flatnonzero(mask)
        if bad.size:
            raise ValueError(f"genome {bad[0]}: {what} ({bad.size} genomes affected)")

    for prefix, fields in (("node", NODE_FIELDS), ("conn", CONN_FIELDS)):
        valid = getattr(pop, f"{prefix}_valid")
        fail(np.any(valid[:, 1:] & ~valid[:, :-1], axis=1), f"{prefix} slots are not a valid prefix")
        for name in fields[:-1]:
            fail(np.any(~valid & (getattr(pop, name) != 0), axis=1), f"empty {prefix} slots of {name} not zero")
    kinds = pop.node_kind
    n_fixed = int(np.sum(pop.node_valid[0] & (kinds[0] != NODE_HIDDEN)) if pop.size else 0)
    fail(np.any(pop.node_id[:, :n_fixed] != np.arange(n_fixed), axis=1) | ~pop.node_valid[:, :n_fixed].all(1),
         "fixed node slots do not hold ids 0..n_fixed-1")
    fail(np.any(kinds[:, :n_fixed] != kinds[0, :n_fixed], axis=1), "fixed node kinds differ from genome 0")
    fail(np.any(pop.node_valid[:, n_fixed:] & (kinds[:, n_fixed:] != NODE_HIDDEN), axis=1),
         "a node after the fixed nodes is not hidden")
    both = pop.node_valid[:, 1:]
    fail(np.any(both & (pop.node_id[:, 1:] <= pop.node_id[:, :-1]), axis=1), "node ids not strictly increasing")
    both = pop.conn_valid[:, 1:]
    fail(np.any(both & (pop.conn_innovation[:, 1:] <= pop.conn_innovation[:, :-1]), axis=1),
         "innovation numbers not strictly increasing")
    valid = pop.conn_valid
    in_slot, in_found = node_slots(pop.node_id, pop.node_valid, pop.conn_in)
    out_slot, out_found = node_slots(pop.node_id, pop.node_valid, pop.conn_out)
    fail(np.any(valid & ~(in_found & out_found), axis=1), "a connection refers to a missing node")
    out_kind = np.take_along_axis(kinds, out_slot, axis=1)
    fail(np.any(valid & ((out_kind == NODE_INPUT) | (out_kind == NODE_BIAS)), axis=1),
         "a connection ends in an input or bias node")
    if feed_forward:
        fail(has_cycle(pop.node_valid.shape[1], in_slot, out_slot, valid), "the connections contain a cycle")
    keys = np.sort(np.where(valid, pair_keys(pop.conn_in, pop.conn_out), -1 - np.arange(valid.shape[1])), axis=1)
    fail(np.any(keys[:, 1:] == keys[:, :-1], axis=1), "two connection genes join the same (in, out) pair")
    innov = pop.conn_innovation[valid].astype(np.int64)
    pair = pair_keys(pop.conn_in[valid], pop.conn_out[valid])
    order = np.lexsort((pair, innov))
    same_innov = innov[order][1:] == innov[order][:-1]
    if np.any(same_innov & (pair[order][1:] != pair[order][:-1])):
        raise ValueError("innovation numbers are inconsistent: one innovation names two (in, out) pairs")
    order = np.lexsort((innov, pair))
    same_pair = pair[order][1:] == pair[order][:-1]
    if one_number_per_pair and np.any(same_pair & (innov[order][1:] != innov[order][:-1])):
        raise ValueError("innovation numbers are inconsistent: one (in, out) pair has two innovations")

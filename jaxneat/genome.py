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
"""

from __future__ import annotations

import dataclasses

import numpy as np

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

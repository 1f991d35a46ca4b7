"""One genome as JSON: node and connection genes as lists, with the format version and the node semantics,
so the file can be read without this package."""

from __future__ import annotations

import io
import json
import os
import tempfile

import numpy as np

from jaxneat.activations import ACTIVATION_NAMES, activation_index
from jaxneat.genome import (
    FIELD_DTYPES, NODE_BIAS, NODE_HIDDEN, NODE_INPUT, NODE_OUTPUT, Genome, Population, validate,
)

FORMAT = "jaxneat-genome"
VERSION = 1
_VALUE = ("value = activation(bias + response * sum(weight * value_in)) over the enabled connections into the "
          "node; input nodes take the inputs in id order, the bias node is 1; outputs in id order; ")
NODE_SEMANTICS = {
    "feed_forward": _VALUE + "the network is feed-forward (the enabled connections form a DAG)",
    "recurrent": _VALUE + ("the network is recurrent: at every step each hidden and output node is computed "
                           "from the previous step's node values (zero at the start), inputs from this step's"),
}
KIND_NAMES = {NODE_INPUT: "input", NODE_BIAS: "bias", NODE_HIDDEN: "hidden", NODE_OUTPUT: "output"}
_KINDS = {name: kind for kind, name in KIND_NAMES.items()}


def genome_to_dict(genome: Genome, recurrent: bool = False) -> dict:
    network = "recurrent" if recurrent else "feed_forward"
    return {
        "format": FORMAT,
        "version": VERSION,
        "network": network,
        "node_semantics": NODE_SEMANTICS[network],
        "fitness": genome.fitness,
        "nodes": [
            {"id": int(i), "kind": KIND_NAMES[int(k)], "activation": ACTIVATION_NAMES[int(a)],
             "bias": float(b), "response": float(r)}
            for i, k, a, b, r in zip(genome.node_id, genome.node_kind, genome.node_activation, genome.node_bias,
                                     genome.node_response)
        ],
        "connections": [
            {"in": int(i), "out": int(o), "weight": float(w), "enabled": bool(e), "innovation": int(n)}
            for i, o, w, e, n in zip(genome.conn_in, genome.conn_out, genome.conn_weight, genome.conn_enabled,
                                     genome.conn_innovation)
        ],
    }


def genome_from_dict(data: dict) -> Genome:
    if data.get("format") != FORMAT:
        raise ValueError(f"format: expected {FORMAT!r}, got {data.get('format')!r}")
    if data.get("version") != VERSION:
        raise ValueError(f"version: this jaxneat reads genome format version {VERSION}, got {data.get('version')!r}")
    network = data.get("network", "feed_forward")  # files written before recurrent networks have no key
    if network not in NODE_SEMANTICS:
        raise ValueError(f"network: expected one of {', '.join(NODE_SEMANTICS)}, got {network!r}")
    nodes, conns = data["nodes"], data["connections"]
    for n in nodes:
        if n["kind"] not in _KINDS:
            raise ValueError(f"nodes: unknown kind {n['kind']!r} (node {n['id']})")

    def column(items, key, name, convert=lambda v: v):
        return np.array([convert(item[key]) for item in items], FIELD_DTYPES[name]).reshape(-1)

    genome = Genome(
        node_id=column(nodes, "id", "node_id"),
        node_kind=column(nodes, "kind", "node_kind", _KINDS.__getitem__),
        node_activation=column(nodes, "activation", "node_activation", activation_index),
        node_bias=column(nodes, "bias", "node_bias"),
        node_response=column(nodes, "response", "node_response"),
        conn_in=column(conns, "in", "conn_in"),
        conn_out=column(conns, "out", "conn_out"),
        conn_weight=column(conns, "weight", "conn_weight"),
        conn_enabled=column(conns, "enabled", "conn_enabled"),
        conn_innovation=column(conns, "innovation", "conn_innovation"),
        fitness=data.get("fitness"),
    )
    validate(Population.from_genomes([genome]), feed_forward=network == "feed_forward")
    return genome


def save_genome(path, genome: Genome, recurrent: bool = False) -> None:
    """Write ``genome`` as JSON, atomically; ``recurrent``: a genome of a recurrent run (cycles allowed, and
    the file says the network is evaluated step by step)."""
    write_atomically(path, json.dumps(genome_to_dict(genome, recurrent), indent=1).encode())


def load_genome(path) -> Genome:
    with open(path) as f:
        return genome_from_dict(json.load(f))


def save_npz(path, **arrays) -> None:
    """``np.savez`` of ``arrays`` to ``path``, atomically (nothing pickled: plain arrays only)."""
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    write_atomically(path, buffer.getvalue())


def write_atomically(path, data: bytes) -> None:
    """Write to a temporary file in the same directory, fsync it, then rename it over ``path``."""
    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(dir=directory, prefix=os.path.basename(path) + ".", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    dir_fd = os.open(directory, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)

"""Host side of network evaluation: :func:`compile_networks` turns a ``Population`` into ``Networks``.

Node semantics follow neat-python's feed-forward network (Stanley & Miikkulainen 2002 for NEAT itself):
an input node takes its value from ``x``, the bias node (if the genome layout has one) is 1, and every hidden
or output node is ``activation(bias + response * sum(weight * value_in))`` over its enabled, valid incoming
connections; a node with no such connection gives ``activation(bias)``.

Once per generation the host reads every genome's topology (NumPy, whole population at once) and computes
each node's depth (longest path from the inputs; 1 for a node fed only by inputs or by nothing). Nodes that
feed another node get a row in the device's value pool: the depth-1 ones ("sources") first, then the deeper
ones ("level nodes", a node of depth d on level d - 2) level after level. Every connection from a non-input
node gets an entry in the list of connections into level nodes (level after level) or in the list of
connections into outputs. ``Networks`` stores all of this as per-genome (P, ...) index arrays; the device
(``jaxneat.network``) builds the population-wide lists from them inside the traced function and loops
over the entries in use, a block at a time.

Shapes are fixed for a run: every array shape and static field depends only on the population size P, the
capacities N and C, the depth capacity and the activation set, never on the topology. The list sizes are
reserved from the capacities (:func:`list_capacities`); the number of levels in use is a traced value. A
population that needs more (a list fuller than its reserve, or a genome deeper than the depth capacity) gets
the reserve doubled until it fits; that changes the shapes (one more compile), is logged on the
``jaxneat`` logger and shows as ``Networks.grown``.

``Networks`` keeps the trainable parameters in the genome's own slot order (``conn_weight (P, C)``,
``node_bias (P, N)``, ``node_response (P, N)``); everything the device builds from them (weight matrices,
packed weights) is built inside the traced function, so gradients with respect to those fields map one to
one onto genome slots, and disabled or empty slots get zero gradient. Swap parameters with
:func:`with_parameters`; to write them back, put ``np.asarray(nets.conn_weight)`` (and ``node_bias``,
``node_response``) into the population's arrays of the same name (``jaxneat.state.replace_parameters`` does so
for chosen genomes of a run): slots without effect are never changed by a gradient step.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from jaxneat.activations import ACTIVATION_FUNCTIONS, ACTIVATION_NAMES, activation_index
from jaxneat.arrays import used_width
from jaxneat.genome import CONN_FIELDS, NODE_BIAS, NODE_HIDDEN, NODE_INPUT, NODE_OUTPUT, Population, next_pow2
from jaxneat.graph import longest_paths

__all__ = ["ListSizes", "Networks", "compile_networks", "default_depth_capacity",
           "list_capacities", "node_depths", "reserved_sizes", "with_parameters"]

LOG = logging.getLogger("jaxneat")
# Smallest list: small populations (e.g. the shards of a few genomes) get lists of one size, so XLA's CPU
# kernels, which depend on the operand sizes, and with them the outputs' last bits, are the same.
MIN_LIST = 256
# Node slots are looked up in a dense (genome, id) table while it has at most this many entries per lookup
# (node ids stay small when splits reuse them; with a fresh id per split they grow, and a sort is cheaper).
_DENSE_LOOKUP_FACTOR = 8


@functools.partial(jax.tree_util.register_dataclass, data_fields=[],
                   meta_fields=["sources", "level_nodes", "level_conns", "final", "depth_capacity"])
@dataclasses.dataclass(frozen=True)
class ListSizes:
    """Static sizes of the device's population-wide lists (from the capacities, see ``list_capacities``)."""

    sources: int  # depth-1 nodes that feed another node
    level_nodes: int  # nodes of depth 2 or more that feed another node
    level_conns: int  # connections from non-input nodes into those nodes
    final: int  # connections from non-input nodes into outputs
    depth_capacity: int  # deepest network: depth_capacity - 1 levels below the sources and outputs

    def values(self) -> tuple[int, ...]:
        """The sizes in field order (``dataclasses.astuple`` without its deep copy, which costs more)."""
        return (self.sources, self.level_nodes, self.level_conns, self.final, self.depth_capacity)

    def doubled_until(self, needed: "ListSizes") -> "ListSizes":
        """Each size doubled until it holds ``needed``'s."""
        grow = lambda size, need: size if need <= size else size * next_pow2(-(-need // size))
        return ListSizes(*(grow(a, b) for a, b in zip(self.values(), needed.values())))


def default_depth_capacity(node_capacity: int, num_input_nodes: int) -> int:
    """The deepest network the node capacity allows (every hidden and output node on one path: outputs may
    feed other nodes), so the depth never outgrows it; ``num_input_nodes`` counts the inputs and the bias
    node. ``forward`` and ``forward_population`` loop only over the depth in use, so a large depth capacity
    costs memory and the length of the reverse-mode scan, not forward time."""
    return max(1, node_capacity - num_input_nodes)


def list_capacities(size: int, node_capacity: int, conn_capacity: int, num_fixed_nodes: int, num_outputs: int,
                    depth_capacity: int) -> ListSizes:
    """The reserved list sizes of a population of ``size`` genomes: per genome, a quarter of its hidden-node
    capacity H as sources and as level nodes, H connections into level nodes (each at least 1), and H / 2
    connections into each output (at least 2); every list at least ``MIN_LIST``. Far above what NEAT runs
    grow to in a few hundred generations; a population that needs more doubles them (module docstring). The
    device loops over the entries in use only, so a large reserve costs memory, not time."""
    hidden = max(1, node_capacity - num_fixed_nodes)
    del conn_capacity  # the lists follow the nodes; a genome's connections are bounded by its nodes' pairs
    at_least = lambda n: max(n, MIN_LIST)
    per_genome = lambda fraction: at_least(size * max(1, int(hidden * fraction)))
    return ListSizes(per_genome(1 / 4), per_genome(1 / 4), per_genome(1),
                     at_least(size * num_outputs * max(2, hidden // 2)), depth_capacity)


@functools.partial(
    jax.tree_util.register_dataclass,
    data_fields=["conn_weight", "node_bias", "node_response", "conn_row", "conn_col", "conn_in_gemm",
                 "conn_src", "conn_inner", "node_mask", "node_act", "depth", "levels", "node_pool",
                 "node_level", "conn_level_entry", "conn_final_entry"],
    meta_fields=["num_inputs", "num_fixed_inputs", "num_outputs", "sizes", "activations"],
)
@dataclasses.dataclass(frozen=True)
class Networks:
    """Compiled networks of P genomes (every array has the leading genome axis P; ``compile_networks``
    gives host NumPy arrays, which a jitted function taking them moves to its device).

    Compiled position ``k`` (0 .. K-1, K = N - num_fixed_inputs) is genome node slot
    ``num_fixed_inputs + k``; outputs are the first ``num_outputs`` positions. The last five fields place
    nodes and connections in the population-wide lists of ``forward_population`` (population positions:
    slicing ``Networks`` along the genome axis keeps them valid for ``forward`` only).
    """

    # Parameters, in the genome's slot order.
    conn_weight: jax.Array  # (P, C) float32
    node_bias: jax.Array  # (P, N) float32
    node_response: jax.Array  # (P, N) float32
    # Every connection slot: input-GEMM row and target position; or source and target positions.
    conn_row: jax.Array  # (P, C) int32, input index (the bias node: num_inputs)
    conn_col: jax.Array  # (P, C) int32, compiled position of the target
    conn_in_gemm: jax.Array  # (P, C) bool, enabled, valid and fed by an input or the bias node
    conn_src: jax.Array  # (P, C) int32, compiled position of a non-input source
    conn_inner: jax.Array  # (P, C) bool, enabled, valid and fed by a non-input node
    node_mask: jax.Array  # (P, K) bool, position holds a valid hidden or output node
    node_act: jax.Array  # (P, K) int32, activation index
    depth: jax.Array  # (P,) int32, the genome's depth (nodes on its longest path; 1 without hidden nodes)
    levels: jax.Array  # (P,) int32, levels its level nodes occupy (1 + the last one's level; 0 if none)
    node_pool: jax.Array  # (P, K) int32, value-pool row of a node that feeds another node, else -1
    node_level: jax.Array  # (P, K) int32, level of a level node, else -1
    conn_level_entry: jax.Array  # (P, C) int32, entry in the list of connections into level nodes, or -1
    conn_final_entry: jax.Array  # (P, C) int32, entry in the list of connections into outputs, or -1
    num_inputs: int  # I, the length of x
    num_fixed_inputs: int  # I, plus 1 if the layout has a bias node
    num_outputs: int  # O
    sizes: ListSizes  # static list sizes and depth capacity
    activations: tuple[int, ...]  # activation indices the compiled code handles

    @property
    def size(self) -> int:
        return self.conn_weight.shape[0]


# --------------------------------------------------------------------------------------------------------
# Topology analysis
# --------------------------------------------------------------------------------------------------------


def fixed_layout(population: Population) -> tuple[int, int, int]:
    """(num_inputs, num_bias, num_outputs) from the fixed node slots; checks every genome agrees."""
    kinds = population.node_kind[0]
    valid = population.node_valid[0]
    n_in = 0
    while n_in < len(kinds) and valid[n_in] and kinds[n_in] == NODE_INPUT:
        n_in += 1
    n_bias = int(n_in < len(kinds) and valid[n_in] and kinds[n_in] == NODE_BIAS)
    n_out = 0
    while (n_in + n_bias + n_out < len(kinds) and valid[n_in + n_bias + n_out]
           and kinds[n_in + n_bias + n_out] == NODE_OUTPUT):
        n_out += 1
    if n_in == 0 or n_out == 0:
        raise ValueError(
            "genome 0: the first node slots must hold the inputs, the optional bias node and the outputs; "
            f"found {n_in} input and {n_out} output nodes"
        )
    n_fixed = n_in + n_bias + n_out
    for name in ("node_kind", "node_id"):
        fixed = getattr(population, name)[:, :n_fixed]
        bad = np.flatnonzero(np.any(fixed != fixed[0], axis=1) | ~population.node_valid[:, :n_fixed].all(1))
        if bad.size:
            raise ValueError(f"genome {bad[0]}: fixed node slots 0..{n_fixed - 1} ({name}) differ from "
                             "genome 0")
    rest_kind = population.node_kind[:, n_fixed:]
    bad = np.argwhere(population.node_valid[:, n_fixed:] & (rest_kind != NODE_HIDDEN))
    if bad.size:
        p, slot = bad[0]
        raise ValueError(f"genome {p}: node slot {slot + n_fixed} after the fixed nodes has kind "
                         f"{rest_kind[p, slot]}, expected NODE_HIDDEN ({NODE_HIDDEN})")
    return n_in, n_bias, n_out


def _connection_slots(population: Population, active: np.ndarray):
    """Node slots (P, C) of the in and out node of every active connection (0 elsewhere), and the active
    connections (genome, slot) with their in and out node slots."""
    P, N = population.node_id.shape
    ids = population.node_id.astype(np.int64)
    valid = population.node_valid
    if np.any(valid & (ids < 0)):
        p = np.argwhere(valid & (ids < 0))[0, 0]
        raise ValueError(f"genome {p}: negative node id")
    span = int(max(ids[valid].max(initial=0), population.conn_in.max(initial=0),
                   population.conn_out.max(initial=0))) + 2
    v_p, v_n = np.nonzero(valid)  # only valid nodes and active connections are looked up
    keys = v_p * span + ids[v_p, v_n]
    a_p, a_c = np.nonzero(active)
    queries = [getattr(population, name)[a_p, a_c].astype(np.int64) for name in ("conn_in", "conn_out")]
    if P * span <= _DENSE_LOOKUP_FACTOR * (keys.size + 2 * a_p.size):
        # A table of every (genome, id): two gathers instead of a sort and two binary searches.
        table = np.full(P * span, -1, np.int32)
        table[keys] = v_n
        dup = keys[table[keys] != v_n]  # a key written twice holds one of its slots only
        find = lambda query: table[query]  # noqa: E731
    else:
        order = np.argsort(keys, kind="stable")
        sorted_keys = keys[order]
        dup = sorted_keys[np.flatnonzero(sorted_keys[1:] == sorted_keys[:-1])]

        def find(query):
            pos = np.minimum(np.searchsorted(sorted_keys, query), max(len(sorted_keys) - 1, 0))
            found = sorted_keys[pos] == query if len(sorted_keys) else np.zeros(len(query), bool)
            return np.where(found, v_n[order[pos]], -1)
    if dup.size:
        first = int(dup.min())
        raise ValueError(f"genome {first // span}: node id {first % span} appears in two valid node slots")
    slots = []
    for name, node in zip(("conn_in", "conn_out"), queries):
        slot = find(a_p * span + np.clip(node, 0, span - 1))
        missing = (slot < 0) | (node < 0)
        if missing.any():
            i = np.flatnonzero(missing)[0]
            raise ValueError(f"genome {a_p[i]}: connection slot {a_c[i]} ({name}) refers to node id {node[i]}, "
                             "which is not a valid node of that genome")
        slots.append(slot)
    in_slot, out_slot = (np.zeros((P, population.conn_capacity), np.int64) for _ in range(2))
    in_slot[a_p, a_c], out_slot[a_p, a_c] = slots
    return in_slot, out_slot, (a_p, a_c, *slots)


def resolve_activations(population: Population, fed: np.ndarray,
                        activations: Sequence[int | str] | None) -> tuple[int, ...]:
    """The activation table indices compiled code must handle (default all), checked against those the
    computed nodes ``fed`` (P, N) use: a ``ValueError`` names a node outside the table or the set."""
    used = np.unique(population.node_activation[fed]).astype(int)
    bad = used[(used < 0) | (used >= len(ACTIVATION_FUNCTIONS))]
    if bad.size:
        p, n = np.argwhere(fed & (population.node_activation == bad[0]))[0]
        raise ValueError(f"genome {p}: node slot {n} has activation index {bad[0]}, outside the table "
                         f"(0..{len(ACTIVATION_FUNCTIONS) - 1})")
    if activations is None:
        return tuple(range(len(ACTIVATION_FUNCTIONS)))
    chosen = tuple(sorted({activation_index(a) if isinstance(a, str) else int(a) for a in activations}))
    missing = sorted(set(used.tolist()) - set(chosen))
    if missing:
        p, n = np.argwhere(fed & np.isin(population.node_activation, missing))[0]
        raise ValueError(f"genome {p}: node slot {n} uses activation {ACTIVATION_NAMES[missing[0]]!r}, "
                         f"which is not in activations={[ACTIVATION_NAMES[a] for a in chosen]}")
    return chosen


def _topology(population: Population, fed: np.ndarray, n_src: int):
    """Enabled valid connections (P, C), their in/out node slots, and every node's depth (P, N)."""
    P, N = population.node_id.shape
    active = population.conn_valid & population.conn_enabled
    in_slot, out_slot, (a_p, _, a_in, a_out) = _connection_slots(population, active)
    into_source = active & (out_slot < n_src)
    if into_source.any():
        p, c = np.argwhere(into_source)[0]
        raise ValueError(f"genome {p}: enabled connection slot {c} ends in an input or bias node")
    depth = longest_paths(fed, a_p * N + a_in, a_p * N + a_out, a_p)
    return active, in_slot, out_slot, depth


def node_depths(population: Population) -> np.ndarray:
    """(P, N) depth of every node: 0 for inputs, the bias node and empty slots; for the others 1 + the
    deepest node feeding them through an enabled connection (1 if none does). The deepest genome has
    ``node_depths(population).max()`` layers; ``ValueError`` for a cycle, as ``compile_networks``."""
    n_in, n_bias, _ = fixed_layout(population)
    return _topology(population, population.computed_nodes(), n_in + n_bias)[3]


def reserved_sizes(population: Population, depth_capacity: int | None = None,
                   layout: tuple[int, int, int] | None = None) -> ListSizes:
    """The list sizes reserved for ``population`` (``list_capacities`` of its size and capacities) with
    ``depth_capacity`` (default: ``default_depth_capacity``); ``layout``: its ``fixed_layout`` if known."""
    n_in, n_bias, n_out = fixed_layout(population) if layout is None else layout
    n_fixed = n_in + n_bias + n_out
    N = population.node_capacity
    depth_capacity = default_depth_capacity(N, n_in + n_bias) if depth_capacity is None else int(depth_capacity)
    if depth_capacity < 1:
        raise ValueError(f"depth_capacity must be >= 1, got {depth_capacity}")
    return list_capacities(population.size, N, population.conn_capacity, n_fixed, n_out, depth_capacity)


def compile_networks(population: Population, activations: Sequence[int | str] | None = None,
                     depth_capacity: int | None = None, min_sizes: ListSizes | None = None) -> Networks:
    """Compile every genome of ``population`` for the device (NumPy topology analysis; the arrays stay on
    the host until a jitted function takes them).

    ``activations``: the activation functions (indices or names) the compiled code must handle. The default,
    the whole table, is always correct and never changes between generations, but evaluates every function
    for every node; pass the run's fixed set of activation options (e.g. the config's) for speed. It is part
    of the compiled code's identity, so keep it the same across generations. A node using an activation
    outside the set is an error.

    ``depth_capacity``: the deepest network the compiled code handles without growing (default
    ``default_depth_capacity``). Shapes depend only on P, N, C, the depth capacity and ``activations``,
    unless the population outgrows a reserve (module docstring; ``sizes`` then differ from
    ``reserved_sizes``, and a warning is logged). ``min_sizes``: sizes to use at least (``NEATBatch`` gives
    its shards one shape with it).

    Raises ``ValueError`` naming the genome for a malformed layout, a connection to a missing node or into an
    input, or a cycle among the enabled connections.
    """
    P, N = population.node_id.shape
    C = population.conn_in.shape[1]
    full = population
    # The analysis runs on the connection slots in use (a view): the capacity's empty tail costs no work.
    used = max(used_width(population.conn_valid), 1)
    population = dataclasses.replace(population, **{name: getattr(population, name)[:, :used]
                                                    for name in CONN_FIELDS})
    n_in, n_bias, n_out = layout = fixed_layout(population)
    n_src = n_in + n_bias  # slots whose value is given: inputs, then the bias node
    reserve = reserved_sizes(full, depth_capacity, layout)
    fed = population.computed_nodes()
    activations_used = resolve_activations(population, fed, activations)

    active, in_slot, out_slot, depth = _topology(population, fed, n_src)

    # Connections from non-input nodes; their sources are the nodes whose values the device keeps.
    inner = active & (in_slot >= n_src)
    e_p, e_c = np.nonzero(inner)
    e_src, e_dst = in_slot[e_p, e_c], out_slot[e_p, e_c]
    feeds = np.zeros((P, N), bool)
    feeds[e_p, e_src] = True
    s_p, s_slot = np.nonzero(feeds & (depth == 1))
    is_level = feeds & (depth >= 2)
    l_p, l_slot = np.nonzero(is_level)
    into_level = is_level[e_p, e_dst]
    into_output = e_dst < n_src + n_out  # also outputs that are level nodes: they get both
    v_p, v_c, v_dst = e_p[into_level], e_c[into_level], e_dst[into_level]
    f_p, f_c = e_p[into_output], e_c[into_output]

    # A level node of depth d is on level d - 2: its sources are on earlier levels (or sources).
    l_level = depth[l_p, l_slot] - 2
    needed = ListSizes(len(s_p), len(l_p), len(v_p), len(f_p), int(depth.max(initial=1)))
    sizes = reserve.doubled_until(needed)
    if sizes != reserve:
        LOG.warning("compile_networks: the population needs %s, more than the reserved %s: lists grown to %s "
                    "(the evaluation compiles for the new shapes)", needed, reserve, sizes)
    if min_sizes is not None:
        sizes = ListSizes(*map(max, sizes.values(), min_sizes.values()))

    # Value-pool rows: the sources, then the level nodes sorted by level (np.nonzero is genome-major, and the
    # sorts are stable). List entries: the connections into level nodes sorted by their target's row (so by
    # level too), those into outputs by target.
    in_order = lambda keys, *index: tuple(i[np.argsort(keys, kind="stable")] for i in index)
    node_pool = np.full((P, N), -1, np.int64)
    node_pool[s_p, s_slot] = np.arange(len(s_p))
    node_pool[in_order(l_level, l_p, l_slot)] = sizes.sources + np.arange(len(l_p))
    node_level = np.full((P, N), -1, np.int64)
    node_level[l_p, l_slot] = l_level
    conn_level_entry = np.full((P, used), -1, np.int64)
    conn_level_entry[in_order(node_pool[v_p, v_dst], v_p, v_c)] = np.arange(len(v_p))
    conn_final_entry = np.full((P, used), -1, np.int64)
    conn_final_entry[in_order(f_p * N + out_slot[f_p, f_c], f_p, f_c)] = np.arange(len(f_p))
    genome_levels = np.zeros(P, np.int64)
    np.maximum.at(genome_levels, l_p, l_level + 1)

    def conn_array(values, empty):
        """(P, C) device array of per-slot ``values`` (P, used); ``empty`` in the slots past those in use."""
        out = np.full((P, C), empty, np.int32 if values.dtype.kind in "iu" else values.dtype)
        out[:, :used] = values
        return out

    position = lambda slot: slot - n_src
    conn_in_gemm = active & (in_slot < n_src)
    arrays = dict(
        conn_weight=full.conn_weight.astype(np.float32),
        node_bias=population.node_bias.astype(np.float32),
        node_response=population.node_response.astype(np.float32),
        conn_row=conn_array(np.where(conn_in_gemm, in_slot, 0), 0),
        conn_col=conn_array(np.where(active, position(out_slot), 0), 0),
        conn_in_gemm=conn_array(conn_in_gemm, False),
        conn_src=conn_array(np.where(inner, position(in_slot), 0), 0),
        conn_inner=conn_array(inner, False),
        node_mask=fed[:, n_src:],
        node_act=population.node_activation[:, n_src:],
        depth=depth.max(axis=1, initial=1),
        levels=genome_levels,
        node_pool=node_pool[:, n_src:],
        node_level=node_level[:, n_src:],
        conn_level_entry=conn_array(conn_level_entry, -1),
        conn_final_entry=conn_array(conn_final_entry, -1),
    )
    # Host arrays: the jitted call that takes them transfers them in its C++ dispatch, several times faster
    # than a jax.device_put of the sixteen arrays here.
    as_device = lambda a: np.ascontiguousarray(a, np.int32 if a.dtype.kind in "iu" else a.dtype)
    return Networks(
        **{name: as_device(a) for name, a in arrays.items()},
        num_inputs=n_in,
        num_fixed_inputs=n_src,
        num_outputs=n_out,
        sizes=sizes,
        activations=activations_used,
    )


def with_parameters(nets: Networks, conn_weight=None, node_bias=None, node_response=None) -> Networks:
    """``nets`` with new parameters, each in the genome's slot order: (P, C), (P, N), (P, N); None keeps."""
    new = {}
    for name, value in (("conn_weight", conn_weight), ("node_bias", node_bias),
                        ("node_response", node_response)):
        if value is None:
            continue
        value = jnp.asarray(value)
        if value.shape != getattr(nets, name).shape:
            raise ValueError(f"{name} has shape {value.shape}, expected {getattr(nets, name).shape}")
        new[name] = value
    return dataclasses.replace(nets, **new)

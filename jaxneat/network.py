"""Feed-forward evaluation of NEAT genomes: host compile (NumPy) and jitted population forward (JAX).

Node semantics follow neat-python's feed-forward network (Stanley & Miikkulainen 2002 for NEAT itself):
an input node takes its value from ``x``, the bias node (if the genome layout has one) is 1, and every hidden
or output node is ``activation(bias + response * sum(weight * value_in))`` over its enabled, valid incoming
connections; a node with no such connection gives ``activation(bias)``.

Host side, once per generation, :func:`compile_networks` reads every genome's topology and computes each
node's depth (longest path from the inputs; 1 for a node fed only by inputs or by nothing), so the device
runs only as many steps as the population's deepest network. Device side, per chunk of samples (samples on
the minor axis, so every gather moves a contiguous row of samples):

1. One GEMM for the whole population gives every connection fed by an input or the bias node, plus the node
   biases: ``Z = W_in (P*K, I+1) @ [x; 1] (I+1, S)``, ``K`` being the (bucketed) number of non-input nodes
   per genome. In NEAT networks most connections come from the inputs, so this is most of the work.
2. Only nodes that feed another node need their value inside the network: the depth-1 ones ("sources") are
   activated from their ``Z`` row; the deeper ones ("level nodes") one ``lax.scan`` step per depth, each
   step gathering the values of their non-input sources.
3. Every output is ``activation(Z + sum of its connections from non-input nodes)`` in one final step.

Per genome, ``Networks`` holds padded lists (sources, level blocks, the connections into them and into the
outputs); the population forward packs them per level into population-wide lists, so padding follows the
population's total per level rather than the widest genome's. ``forward`` (one genome) uses the genome's
own lists.

``Networks`` keeps the trainable parameters in the genome's own slot order (``conn_weight (P, C)``,
``node_bias (P, N)``, ``node_response (P, N)``) next to integer index arrays; the dense matrices are built
inside the traced function, so gradients with respect to those fields map one to one onto genome slots
(disabled or empty slots get zero gradient). Swap parameters with :func:`with_parameters`; to write them
back, put ``np.asarray(nets.conn_weight)`` (and ``node_bias``, ``node_response``) into the population's
arrays of the same name (``jaxneat.neat.replace_parameters`` does so for chosen genomes of a run): slots
without effect were never changed by a gradient step, so they keep the population's values.

Every array shape depends only on the population size, the genomes' capacities and bucketed maxima (see
:func:`bucket`), so a new generation or seed with the same buckets reuses the compiled code; pass the previous
generation as ``grow_from`` so that the buckets only grow during a run.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable, Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxneat.activations import ACTIVATION_FUNCTIONS, ACTIVATION_NAMES, activation_index
from jaxneat.genome import NODE_BIAS, NODE_HIDDEN, NODE_INPUT, NODE_OUTPUT, Population

__all__ = [
    "Networks",
    "bucket",
    "compile_networks",
    "forward",
    "forward_population",
    "population_loss",
    "with_parameters",
]

_DROP = 1 << 30  # entry of a padding element: out of bounds, so scatters drop it

_INDEX_FIELDS = (
    "conn_row", "conn_col", "conn_in_gemm", "node_mask", "node_act",
    "source_node", "source_mask", "source_entry", "level_node", "level_mask", "level_entry",
    "edge_conn", "edge_src", "edge_tgt", "edge_mask", "edge_entry", "edge_row",
    "final_conn", "final_src", "final_out", "final_mask", "final_entry", "final_row",
)


@functools.partial(
    jax.tree_util.register_dataclass,
    data_fields=["conn_weight", "node_bias", "node_response", *_INDEX_FIELDS],
    meta_fields=["num_inputs", "num_fixed_inputs", "num_outputs", "activations", "packed"],
)
@dataclasses.dataclass(frozen=True)
class Networks:
    """Compiled networks of P genomes (every array field has the leading genome axis P).

    Compiled position ``k`` (0 .. K-1) is genome node slot ``num_fixed_inputs + k``; outputs are the first
    ``num_outputs`` positions. A genome's value pool holds its U sources, then ``Lh`` level blocks of T nodes
    (level ``l`` = depth ``l + 2``): local pool position ``q < U`` is source ``q``, else level
    ``(q - U) // T``, entry ``(q - U) % T``. The ``*_entry`` and ``*_row`` fields place each element in the
    population-wide lists (sizes ``packed``) that ``forward_population`` uses; a one-genome slice ignores
    them.
    """

    # Parameters, in the genome's slot order.
    conn_weight: jax.Array  # (P, C) float32
    node_bias: jax.Array  # (P, N) float32
    node_response: jax.Array  # (P, N) float32
    # Input GEMM: connections fed by an input or the bias node.
    conn_row: jax.Array  # (P, C) int32, input index (the bias node: num_inputs)
    conn_col: jax.Array  # (P, C) int32, compiled position of the target
    conn_in_gemm: jax.Array  # (P, C) bool, enabled, valid and fed by an input or the bias node
    node_mask: jax.Array  # (P, K) bool, position holds a valid hidden or output node
    node_act: jax.Array  # (P, K) int32, activation index
    # Depth-1 nodes that feed other nodes.
    source_node: jax.Array  # (P, U) int32, compiled position
    source_mask: jax.Array  # (P, U) bool
    source_entry: jax.Array  # (P, U) int32, entry in the population's source list
    # Deeper nodes that feed other nodes, by level, and the connections from non-input nodes into them.
    level_node: jax.Array  # (P, Lh, T) int32, compiled position
    level_mask: jax.Array  # (P, Lh, T) bool
    level_entry: jax.Array  # (P, Lh, T) int32, entry in the population's list of that level
    edge_conn: jax.Array  # (P, Lh, E) int32, connection slot
    edge_src: jax.Array  # (P, Lh, E) int32, local pool position of the source
    edge_tgt: jax.Array  # (P, Lh, E) int32, entry of the target in its level block (ascending)
    edge_mask: jax.Array  # (P, Lh, E) bool
    edge_entry: jax.Array  # (P, Lh, E) int32, entry in the population's list of that level
    edge_row: jax.Array  # (P, Lh, E) int32, row of the source in the population's value pool
    # Connections from non-input nodes into the outputs.
    final_conn: jax.Array  # (P, F) int32, connection slot
    final_src: jax.Array  # (P, F) int32, local pool position of the source
    final_out: jax.Array  # (P, F) int32, output index (ascending)
    final_mask: jax.Array  # (P, F) bool
    final_entry: jax.Array  # (P, F) int32, entry in the population's list
    final_row: jax.Array  # (P, F) int32, row of the source in the population's value pool
    num_inputs: int  # I, the length of x
    num_fixed_inputs: int  # I, plus 1 if the layout has a bias node
    num_outputs: int  # O
    activations: tuple[int, ...]  # activation indices the compiled code handles
    packed: tuple[int, ...]  # population-wide list sizes: sources; nodes and connections of the first
    # level; nodes and connections of each deeper level; connections into outputs

    @property
    def size(self) -> int:
        return self.conn_weight.shape[0]

    def _sizes(self) -> tuple[int, ...]:
        """(K, U, Lh, T, E, F) + packed: every bucketed size."""
        return (self.node_mask.shape[-1], self.source_node.shape[-1], *self.level_node.shape[-2:],
                self.edge_conn.shape[-1], self.final_conn.shape[-1], *self.packed)


def bucket(n: int) -> int:
    """Round ``n`` up to the next of 0, 1, 2, 3, 4, 6, 8, 12, 16, 24, ... (powers of two and 1.5x them)."""
    if n <= 0:
        return 0
    power = 1 << (int(n) - 1).bit_length()
    three_quarters = 3 * power // 4
    return three_quarters if n <= three_quarters and power >= 4 else power


# --------------------------------------------------------------------------------------------------------
# Host side
# --------------------------------------------------------------------------------------------------------


def _fixed_layout(population: Population) -> tuple[int, int, int]:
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
            raise ValueError(f"genome {bad[0]}: fixed node slots 0..{n_fixed - 1} ({name}) differ from genome 0")
    rest_kind = population.node_kind[:, n_fixed:]
    bad = np.argwhere(population.node_valid[:, n_fixed:] & (rest_kind != NODE_HIDDEN))
    if bad.size:
        p, slot = bad[0]
        raise ValueError(f"genome {p}: node slot {slot + n_fixed} after the fixed nodes has kind "
                         f"{rest_kind[p, slot]}, expected NODE_HIDDEN ({NODE_HIDDEN})")
    return n_in, n_bias, n_out


def _connection_slots(population: Population, active: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Node slots (P, C) of the in and out node of every active connection (0 elsewhere)."""
    P, N = population.node_id.shape
    ids = population.node_id.astype(np.int64)
    valid = population.node_valid
    if np.any(valid & (ids < 0)):
        p = np.argwhere(valid & (ids < 0))[0, 0]
        raise ValueError(f"genome {p}: negative node id")
    span = int(max(ids[valid].max(initial=0), population.conn_in.max(initial=0),
                   population.conn_out.max(initial=0))) + 2
    genome = np.arange(P, dtype=np.int64)[:, None]
    keys = np.where(valid, genome * span + ids, P * span).ravel()
    order = np.argsort(keys, kind="stable")
    sorted_keys = keys[order]
    dup = np.flatnonzero((sorted_keys[1:] == sorted_keys[:-1]) & (sorted_keys[1:] < P * span))
    if dup.size:
        key = sorted_keys[dup[0]]
        raise ValueError(f"genome {key // span}: node id {key % span} appears in two valid node slots")
    slots = []
    for name in ("conn_in", "conn_out"):
        node = getattr(population, name).astype(np.int64)
        query = np.where(active, genome * span + np.clip(node, 0, span - 1), 0)
        pos = np.minimum(np.searchsorted(sorted_keys, query), len(sorted_keys) - 1)
        missing = active & ((sorted_keys[pos] != query) | (node < 0))
        if missing.any():
            p, c = np.argwhere(missing)[0]
            raise ValueError(f"genome {p}: connection slot {c} ({name}) refers to node id {node[p, c]}, "
                             "which is not a valid node of that genome")
        slots.append(np.where(active, order[pos] % N, 0))
    return slots[0], slots[1]


def _depths(fed: np.ndarray, src: np.ndarray, dst: np.ndarray, genome_of_edge: np.ndarray,
            shape: tuple[int, int]) -> np.ndarray:
    """Longest-path depth of every node (P, N): 0 for inputs and empty slots, >= 1 for the other nodes.

    ``fed`` (P, N) marks valid non-input nodes; ``src``/``dst`` are flat node indices of the active edges.
    Jacobi relaxation: a DAG of N nodes converges within N sweeps, while a node on a cycle exceeds depth N
    after N sweeps, which names the cyclic genomes.
    """
    P, N = shape
    base = fed.astype(np.int64).ravel()
    depth = base.copy()
    for _ in range(N + 1):
        new = base.copy()
        np.maximum.at(new, dst, depth[src] + 1)
        if np.array_equal(new, depth):
            return depth.reshape(P, N)
        depth = new
    cyclic = np.unique(genome_of_edge[depth[dst] > N])
    raise ValueError(f"genome {cyclic[0]}: the enabled connections contain a cycle (a feed-forward network "
                     f"must be a DAG); cyclic genomes: {cyclic.tolist()}")


def _rank_in_groups(group: np.ndarray, key: np.ndarray | None = None) -> np.ndarray:
    """0-based rank of each element among the elements of its group, ordered by ``key`` (default: position)."""
    order = np.lexsort((np.arange(len(group)) if key is None else key, group))
    sorted_group = group[order]
    starts = np.flatnonzero(np.r_[True, sorted_group[1:] != sorted_group[:-1]])
    counts = np.diff(np.r_[starts, len(group)])
    rank_sorted = np.arange(len(group)) - np.repeat(starts, counts)
    rank = np.empty_like(rank_sorted)
    rank[order] = rank_sorted
    return rank


def _entries(P: int, genome: np.ndarray, level: np.ndarray, rank: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Entry of each element (genome, level, rank within the genome's level) in its level's
    population-wide, genome-major list, and the size of every level's list."""
    counts = np.zeros((int(level.max(initial=0)) + 1, P), np.int64)
    np.add.at(counts, (level, genome), 1)
    start = np.cumsum(counts, axis=1) - counts
    return start[level, genome] + rank, counts.sum(axis=1)


def _resolve_activations(population: Population, fed: np.ndarray,
                         activations: Sequence[int | str] | None) -> tuple[int, ...]:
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


def compile_networks(population: Population, activations: Sequence[int | str] | None = None,
                     grow_from: Networks | None = None) -> Networks:
    """Compile every genome of ``population`` for the device (NumPy topology analysis, then transfer).

    ``activations``: the activation functions (indices or names) the compiled code must handle. The default,
    the whole table, is always correct and never changes between generations, but evaluates every function
    for every node; pass the run's fixed set of activation options (e.g. the config's) for speed. It is part
    of the compiled code's identity, so keep it the same across generations. A node using an activation
    outside the set is an error.

    ``grow_from``: the previous generation's ``Networks``; every bucketed size is then at least its size, so
    within a run the shapes only grow and the compiled code is reused until a bucket is outgrown (runs of
    other seeds grow through the same buckets and reuse it too).

    Raises ``ValueError`` naming the genome for a malformed layout, a connection to a missing node or into an
    input, or a cycle among the enabled connections.
    """
    P, N = population.node_id.shape
    n_in, n_bias, n_out = _fixed_layout(population)
    n_src = n_in + n_bias  # slots whose value is given: inputs, then the bias node
    kind = population.node_kind
    fed = population.node_valid & ((kind == NODE_HIDDEN) | (kind == NODE_OUTPUT))
    activations_used = _resolve_activations(population, fed, activations)

    active = population.conn_valid & population.conn_enabled
    in_slot, out_slot = _connection_slots(population, active)
    into_source = active & (out_slot < n_src)
    if into_source.any():
        p, c = np.argwhere(into_source)[0]
        raise ValueError(f"genome {p}: enabled connection slot {c} ends in an input or bias node")
    a_p, a_c = np.nonzero(active)
    depth = _depths(fed, a_p * N + in_slot[a_p, a_c], a_p * N + out_slot[a_p, a_c], a_p, (P, N))

    floor = grow_from._sizes() if grow_from is not None else (0,) * 12
    grown = lambda n, i: max(bucket(n), floor[i])
    per_genome_max = lambda genome: int(np.bincount(genome, minlength=1).max())

    # Non-input positions: outputs, then hidden slots up to the last valid one (bucketed).
    last_slot = int(np.where(population.node_valid, np.arange(N), -1).max())
    K = n_out + min(max(bucket(last_slot + 1 - (n_src + n_out)), floor[0] - n_out), N - n_src - n_out)

    # Connections from non-input nodes; their sources are the nodes the device must keep values of.
    e_p, e_c = np.nonzero(active & (in_slot >= n_src))
    e_src, e_dst = in_slot[e_p, e_c], out_slot[e_p, e_c]
    feeds = np.zeros((P, N), bool)
    feeds[e_p, e_src] = True
    rank = np.zeros((P, N), np.int64)  # entry of a node in its genome's sources or level block
    s_p, s_slot = np.nonzero(feeds & (depth == 1))
    rank[s_p, s_slot] = _rank_in_groups(s_p)
    l_p, l_slot = np.nonzero(feeds & (depth >= 2))
    l_level = depth[l_p, l_slot] - 2
    rank[l_p, l_slot] = _rank_in_groups(l_p * N + l_level)
    U = grown(per_genome_max(s_p), 1)
    Lh = grown(int(l_level.max(initial=-1)) + 1, 2)
    T = grown(int(rank[l_p, l_slot].max(initial=-1)) + 1, 3)
    pool = np.where(depth >= 2, U + (depth - 2) * T + rank, rank)  # local pool position of a feeding node

    # Connections into level nodes, by the target's level and in the order of the targets' entries.
    into_level = feeds[e_p, e_dst] & (depth[e_p, e_dst] >= 2)
    v_p, v_c, v_src, v_dst = e_p[into_level], e_c[into_level], e_src[into_level], e_dst[into_level]
    v_level = depth[v_p, v_dst] - 2
    v_rank = _rank_in_groups(v_p * N + v_level, key=rank[v_p, v_dst])
    E = grown(int(v_rank.max(initial=-1)) + 1, 4)
    # Connections into outputs (also those into outputs that are level nodes), in output order.
    into_output = e_dst < n_src + n_out
    f_p, f_c, f_src, f_out = e_p[into_output], e_c[into_output], e_src[into_output], e_dst[into_output] - n_src
    f_rank = _rank_in_groups(f_p, key=f_out)
    F = grown(int(f_rank.max(initial=-1)) + 1, 5)

    # Population-wide lists (genome-major): each element's entry and each list's size; the first level
    # gets its own size, the deeper ones share the largest of theirs.
    s_rank, l_rank = rank[s_p, s_slot], rank[l_p, l_slot]
    s_entry, s_total = _entries(P, s_p, 0 * s_p, s_rank)
    l_entry, l_total = _entries(P, l_p, l_level, l_rank)
    v_entry, v_total = _entries(P, v_p, v_level, v_rank)
    f_entry, f_total = _entries(P, f_p, 0 * f_p, f_rank)
    packed = (grown(s_total[0], 6), grown(l_total[0], 7), grown(v_total[0], 8),
              grown(l_total[1:].max(initial=0), 9), grown(v_total[1:].max(initial=0), 10), grown(f_total[0], 11))
    n_sources, head_nodes, _, tail_nodes, _, _ = packed
    level_start = n_sources + np.r_[0, head_nodes + tail_nodes * np.arange(max(Lh - 1, 0))]
    zero_row = n_sources + min(Lh, 1) * head_nodes + max(Lh - 1, 0) * tail_nodes
    pool_row = np.zeros((P, N), np.int64)  # row of a feeding node in the population's value pool
    pool_row[s_p, s_slot] = s_entry
    pool_row[l_p, l_slot] = level_start[l_level] + l_entry

    def table(shape, fill, index, values):
        out = np.full(shape, fill, np.int32)
        out[index] = values
        return out

    s_at, l_at, v_at, f_at = (s_p, s_rank), (l_p, l_level, l_rank), (v_p, v_level, v_rank), (f_p, f_rank)
    arrays = dict(
        source_node=table((P, U), 0, s_at, s_slot - n_src),
        source_mask=table((P, U), 0, s_at, 1).astype(bool),
        source_entry=table((P, U), _DROP, s_at, s_entry),
        level_node=table((P, Lh, T), 0, l_at, l_slot - n_src),
        level_mask=table((P, Lh, T), 0, l_at, 1).astype(bool),
        level_entry=table((P, Lh, T), _DROP, l_at, l_entry),
        edge_conn=table((P, Lh, E), 0, v_at, v_c),
        edge_src=table((P, Lh, E), 0, v_at, pool[v_p, v_src]),
        edge_tgt=table((P, Lh, E), 0, v_at, rank[v_p, v_dst]),
        edge_mask=table((P, Lh, E), 0, v_at, 1).astype(bool),
        edge_entry=table((P, Lh, E), _DROP, v_at, v_entry),
        edge_row=table((P, Lh, E), zero_row, v_at, pool_row[v_p, v_src]),
        final_conn=table((P, F), 0, f_at, f_c),
        final_src=table((P, F), 0, f_at, pool[f_p, f_src]),
        final_out=table((P, F), 0, f_at, f_out),
        final_mask=table((P, F), 0, f_at, 1).astype(bool),
        final_entry=table((P, F), _DROP, f_at, f_entry),
        final_row=table((P, F), zero_row, f_at, pool_row[f_p, f_src]),
    )
    conn_in_gemm = active & (in_slot < n_src)
    positions = slice(n_src, n_src + K)
    arrays.update(
        conn_weight=population.conn_weight.astype(np.float32),
        node_bias=population.node_bias.astype(np.float32),
        node_response=population.node_response.astype(np.float32),
        conn_row=np.where(conn_in_gemm, in_slot, 0).astype(np.int32),
        conn_col=np.where(conn_in_gemm, out_slot - n_src, 0).astype(np.int32),
        conn_in_gemm=conn_in_gemm,
        node_mask=fed[:, positions],
        node_act=population.node_activation[:, positions].astype(np.int32),
    )
    return Networks(
        **jax.device_put({name: np.ascontiguousarray(value) for name, value in arrays.items()}),
        num_inputs=n_in,
        num_fixed_inputs=n_src,
        num_outputs=n_out,
        activations=activations_used,
        packed=packed,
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


# --------------------------------------------------------------------------------------------------------
# Device side
# --------------------------------------------------------------------------------------------------------


class _Levels(NamedTuple):
    """Packed level blocks (leading axis: level) and the connections into them."""

    rows: jax.Array  # (L, nodes) Z row of every level node
    act: jax.Array  # (L, nodes)
    src: jax.Array  # (L, connections) pool row of the source (the zero row for padding)
    tgt: jax.Array  # (L, connections) entry of the target in its packed level, ascending
    w: jax.Array  # (L, connections) response-scaled weight (0 for padding)


class _Dense(NamedTuple):
    """Population-wide evaluation arrays, built from ``Networks`` inside the traced function.

    The value pool of a sample chunk holds the sources, the first level block, the other level blocks
    (each level packed to the size of the widest one after the first: level sizes fall fast with depth,
    so the first level gets its own size) and one row of zeros that padding connections read.
    """

    w_in: jax.Array  # (P*K, I+1): input GEMM, last column = bias node weights + node biases
    source_rows: jax.Array  # (sources,) Z row of every source
    source_act: jax.Array  # (sources,)
    head: _Levels  # the first level (depth 2)
    tail: _Levels  # the deeper levels
    final_src: jax.Array  # (output connections,) pool row of the source
    final_tgt: jax.Array  # (output connections,) output row (genome * O + output), ascending
    final_w: jax.Array  # (output connections,)
    out_act: jax.Array  # (P*O,)


def _activate(z, act, activations):
    """Row r of ``z`` (rows, S) through activation ``act[r]``, for the static set ``activations``."""
    out = ACTIVATION_FUNCTIONS[activations[-1]](z)
    for a in activations[:-1]:
        out = jnp.where(act[:, None] == a, ACTIVATION_FUNCTIONS[a](z), out)
    return out


class _Lists(NamedTuple):
    """Where the elements of each genome's lists go in the packed lists of one evaluation."""

    sizes: tuple[int, ...]  # sources; first-level nodes and connections; deeper-level ones; output conns
    source_entry: jax.Array  # (P, U)
    level_entry: jax.Array  # (P, Lh, T)
    edge_entry: jax.Array  # (P, Lh, E)
    edge_row: jax.Array  # (P, Lh, E) pool row of the source
    final_entry: jax.Array  # (P, F)
    final_row: jax.Array  # (P, F)


def _population_lists(nets: Networks) -> _Lists:
    """The population-wide packing computed on the host."""
    return _Lists(nets.packed, nets.source_entry, nets.level_entry, nets.edge_entry, nets.edge_row,
                  nets.final_entry, nets.final_row)


def _genome_lists(nets: Networks) -> _Lists:
    """Each genome's own lists unchanged (for one genome: its local pool positions are the pool rows)."""
    U, (Lh, T), E, F = (nets.source_node.shape[-1], nets.level_node.shape[-2:], nets.edge_conn.shape[-1],
                        nets.final_conn.shape[-1])
    local = lambda mask: jnp.where(mask, jnp.arange(mask.shape[-1]), _DROP)
    zero_row = U + Lh * T
    return _Lists((U, T, E, T, E, F), local(nets.source_mask), local(nets.level_mask), local(nets.edge_mask),
                  jnp.where(nets.edge_mask, nets.edge_src, zero_row), local(nets.final_mask),
                  jnp.where(nets.final_mask, nets.final_src, zero_row))


def _packed(values, entry, capacity, fill):
    """Scatter ``values`` (L, M) to their ``entry`` in lists (L, capacity); entries >= capacity are dropped."""
    rows = jnp.arange(values.shape[0])[:, None]
    return jnp.full((values.shape[0], capacity), fill, values.dtype).at[rows, entry].set(values, mode="drop")


def _dense(nets: Networks, lists: _Lists) -> _Dense:
    """Build the evaluation arrays: the input GEMM matrix and the packed lists."""
    P, K = nets.node_mask.shape
    _, Lh, T = nets.level_node.shape
    O = nets.num_outputs
    n_sources, head_nodes, head_edges, tail_nodes, tail_edges, n_final = lists.sizes
    first = nets.num_fixed_inputs
    genome = jnp.arange(P)[:, None]
    g3 = genome[:, :, None]
    response = jnp.where(nets.node_mask, nets.node_response[:, first:first + K], 0.0)
    bias = jnp.where(nets.node_mask, nets.node_bias[:, first:first + K], 0.0)
    w = jnp.where(nets.conn_in_gemm, nets.conn_weight * response[genome, nets.conn_col], 0.0)
    w_in = jnp.zeros((P, K, nets.num_inputs + 1), jnp.float32)
    w_in = w_in.at[genome, nets.conn_col, nets.conn_row].add(w)
    w_in = w_in.at[:, :, nets.num_inputs].add(bias)

    def weights(conn, target, mask):
        """Response-scaled weights of connections ``conn`` into compiled positions ``target`` (P, ...)."""
        flat_conn, flat_target = conn.reshape(P, -1), target.reshape(P, -1)
        w = (jnp.take_along_axis(nets.conn_weight, flat_conn, axis=1)
             * jnp.take_along_axis(response, flat_target, axis=1))
        return jnp.where(mask, w.reshape(conn.shape), 0.0)

    flat = lambda a: a.reshape(1, -1)  # (P, X) -> (1, P*X)
    by_level = lambda a: jnp.swapaxes(a, 0, 1).reshape(Lh, P * a.shape[2])  # (P, Lh, X) -> (Lh, P*X)
    zero_row = n_sources + min(Lh, 1) * head_nodes + max(Lh - 1, 0) * tail_nodes
    edge_target = jnp.take_along_axis(nets.level_node, nets.edge_tgt, axis=2)
    level_rows, level_act = by_level(g3 * K + nets.level_node), by_level(nets.node_act[g3, nets.level_node])
    edge_src, edge_w = by_level(lists.edge_row), by_level(weights(nets.edge_conn, edge_target, nets.edge_mask))
    edge_tgt = by_level(jnp.take_along_axis(lists.level_entry, nets.edge_tgt, axis=2))
    node_entry, conn_entry = by_level(lists.level_entry), by_level(lists.edge_entry)

    def levels(part, nodes, conns):
        """Packed lists of the levels ``part``, of ``nodes`` level nodes and ``conns`` connections each."""
        node_list = lambda values, fill: _packed(values[part], node_entry[part], nodes, fill)
        conn_list = lambda values, fill: _packed(values[part], conn_entry[part], conns, fill)
        return _Levels(rows=node_list(level_rows, 0), act=node_list(level_act, 0),
                       src=conn_list(edge_src, zero_row), tgt=conn_list(edge_tgt, max(nodes - 1, 0)),
                       w=conn_list(edge_w, 0.0))

    source_entry, final_entry = flat(lists.source_entry), flat(lists.final_entry)
    return _Dense(
        w_in=w_in.reshape(P * K, -1),
        source_rows=_packed(flat(genome * K + nets.source_node), source_entry, n_sources, 0)[0],
        source_act=_packed(flat(nets.node_act[genome, nets.source_node]), source_entry, n_sources, 0)[0],
        head=levels(slice(0, 1), head_nodes, head_edges),
        tail=levels(slice(1, None), tail_nodes, tail_edges),
        final_src=_packed(flat(lists.final_row), final_entry, n_final, zero_row)[0],
        final_tgt=_packed(flat(genome * O + nets.final_out), final_entry, n_final, P * O - 1)[0],
        final_w=_packed(flat(weights(nets.final_conn, nets.final_out, nets.final_mask)), final_entry,
                        n_final, 0.0)[0],
        out_act=nets.node_act[:, :O].reshape(-1),
    )


def _evaluate_chunk(nets: Networks, dense: _Dense, x_t: jax.Array) -> jax.Array:
    """Outputs (P, O, S) of every genome for one chunk ``x_t`` (I+1, S) whose last row is ones."""
    P, K = nets.node_mask.shape
    O = nets.num_outputs
    S = x_t.shape[1]
    z = dense.w_in @ x_t
    out = z.reshape(P, K, S)[:, :O].reshape(P * O, S)
    if dense.final_src.shape[0]:
        n_sources = dense.source_rows.shape[0]
        head_nodes, tail_nodes = dense.head.rows.shape[1], dense.tail.rows.shape[1]
        n_tail = dense.tail.rows.shape[0]
        pool = jnp.concatenate([_activate(z[dense.source_rows], dense.source_act, nets.activations),
                                jnp.zeros((dense.head.rows.shape[0] * head_nodes + n_tail * tail_nodes + 1, S))])

        def level(pool, start, rows, act, src, tgt, w):
            pre = z[rows] + jax.ops.segment_sum(w[:, None] * pool[src], tgt, num_segments=rows.shape[0],
                                                indices_are_sorted=True)
            # The barrier keeps the block out of the update's fusion, so the pool is updated in place.
            block = jax.lax.optimization_barrier(_activate(pre, act, nets.activations))
            return jax.lax.dynamic_update_slice(pool, block, (start, 0))

        if dense.head.rows.shape[0]:
            pool = level(pool, n_sources, *(a[0] for a in dense.head))
        if n_tail:
            starts = n_sources + head_nodes + tail_nodes * jnp.arange(n_tail)
            pool, _ = jax.lax.scan(lambda pool, xs: (level(pool, *xs), None), pool, (starts, *dense.tail))
        out = out + jax.ops.segment_sum(dense.final_w[:, None] * pool[dense.final_src], dense.final_tgt,
                                        num_segments=P * O, indices_are_sorted=True)
    return _activate(out, dense.out_act, nets.activations).reshape(P, O, S)


def _sample_chunks(nets: Networks, x, chunk_size: int | None):
    """x (S, I) -> chunks (n, I+1, chunk) with a ones row, and the (n, chunk) mask of real samples."""
    x = jnp.asarray(x, jnp.float32)
    if x.ndim != 2 or x.shape[1] != nets.num_inputs:
        raise ValueError(f"x has shape {x.shape}, expected (batch, {nets.num_inputs}) or ({nets.num_inputs},)")
    S = x.shape[0]
    chunk = S if chunk_size is None else min(int(chunk_size), S)
    if chunk < 1:
        raise ValueError(f"chunk_size must be >= 1 and x must hold samples; got {chunk_size} and {S} samples")
    n = -(-S // chunk)
    x = jnp.pad(x, ((0, n * chunk - S), (0, 0)), mode="edge")
    x_t = jnp.concatenate([x, jnp.ones((n * chunk, 1), x.dtype)], axis=1)
    x_t = x_t.reshape(n, chunk, -1).transpose(0, 2, 1)
    mask = (jnp.arange(n * chunk) < S).reshape(n, chunk)
    return x_t, mask


def _forward(nets: Networks, dense: _Dense, x, chunk_size: int | None) -> jax.Array:
    x = jnp.asarray(x, jnp.float32)
    single = x.ndim == 1
    x_t, _ = _sample_chunks(nets, x[None] if single else x, chunk_size)
    if x_t.shape[0] == 1:
        out = _evaluate_chunk(nets, dense, x_t[0])[None]
    else:
        out = jax.lax.map(lambda chunk: _evaluate_chunk(nets, dense, chunk), x_t)
    n, P, O, S_chunk = out.shape
    out = out.transpose(1, 0, 3, 2).reshape(P, n * S_chunk, O)
    return out[:, 0] if single else out[:, :x.shape[0]]


@functools.partial(jax.jit, static_argnames=("chunk_size",))
def forward_population(nets: Networks, x, chunk_size: int | None = None) -> jax.Array:
    """Every genome on the same inputs: x (batch, I) -> (P, batch, O); x (I,) -> (P, O).

    ``chunk_size`` evaluates the batch in chunks of that many samples (default: one chunk), which bounds
    the working memory; the result is the same.
    """
    return _forward(nets, _dense(nets, _population_lists(nets)), x, chunk_size)


@jax.jit
def forward(net: Networks, x) -> jax.Array:
    """One genome (``Networks`` without the leading axis): x (I,) -> (O,), x (batch, I) -> (batch, O).

    Its level lists are the genome's own (not the population's packed ones), so ``jax.vmap(forward)`` over
    a population costs what each genome needs, and it runs inside any jitted or vmapped user code.
    """
    nets = jax.tree.map(lambda a: a[None], net)
    return _forward(nets, _dense(nets, _genome_lists(nets)), x, None)[0]


@functools.partial(jax.jit, static_argnames=("loss_fn", "chunk_size"))
def population_loss(nets: Networks, x, y, loss_fn: Callable, chunk_size: int = 1024) -> jax.Array:
    """Per-genome sum over samples of ``loss_fn(prediction (O,), target)``: (P,), fused and chunked.

    ``y`` is an array (or pytree of arrays) with the samples on its leading axis; ``loss_fn`` maps one
    sample's prediction and target to a scalar (any per-sample score works: a fitness is a sum too). The
    samples are processed ``chunk_size`` at a time and reduced inside the chunk, so the (P, samples, O)
    outputs never exist at once. Jitted with ``loss_fn`` and ``chunk_size`` static: pass the same function
    object every generation (a module-level function, not a fresh lambda) to reuse the compiled code.
    """
    x_t, mask = _sample_chunks(nets, x, chunk_size)
    n, _, chunk = x_t.shape
    S = jnp.shape(x)[0]

    def split(leaf):
        leaf = jnp.asarray(leaf)
        if leaf.shape[:1] != (S,):
            raise ValueError(f"y leaf has shape {leaf.shape}; its leading axis must be the {S} samples")
        pad = [(0, n * chunk - S)] + [(0, 0)] * (leaf.ndim - 1)
        return jnp.pad(leaf, pad, mode="edge").reshape(n, chunk, *leaf.shape[1:])

    y_chunks = jax.tree.map(split, y)
    dense = _dense(nets, _population_lists(nets))
    per_genome = jax.vmap(jax.vmap(loss_fn, in_axes=(1, 0)), in_axes=(0, None))

    def body(total, chunk_inputs):
        x_chunk, y_chunk, real = chunk_inputs
        losses = per_genome(_evaluate_chunk(nets, dense, x_chunk), y_chunk)
        if losses.shape != (nets.size, chunk):
            raise ValueError(f"loss_fn must return a scalar per sample; got shape {losses.shape[2:]}")
        return total + jnp.sum(jnp.where(real, losses, 0.0), axis=1), None

    total, _ = jax.lax.scan(body, jnp.zeros(nets.size, jnp.float32), (x_t, y_chunks, mask))
    return total

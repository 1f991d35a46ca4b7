"""Feed-forward evaluation of NEAT genomes: host compile (NumPy) and jitted population forward (JAX).

Node semantics follow neat-python's feed-forward network (Stanley & Miikkulainen 2002 for NEAT itself):
an input node takes its value from ``x``, the bias node (if the genome layout has one) is 1, and every hidden
or output node is ``activation(bias + response * sum(weight * value_in))`` over its enabled, valid incoming
connections; a node with no such connection gives ``activation(bias)``.

Host side, once per generation, :func:`compile_networks` reads the topology of every genome and computes
each node's depth (longest path from the inputs; 1 for a node fed only by inputs or by nothing), so the
device runs only as many steps as the population's deepest network. Device side, per chunk of samples
(samples on the minor axis, so every gather moves a contiguous row of samples):

1. One GEMM for the whole population gives every connection fed by an input or the bias node, plus the node
   biases: ``Z = W_in (P*K, I+1) @ [x; 1] (I+1, S)``, ``K`` being the (bucketed) number of non-input nodes
   per genome. ``A = activation(Z)`` is then final for every depth-1 node.
2. Deeper nodes are grouped by depth into per-genome level blocks; one ``lax.scan`` step per level gathers
   the values of their non-input sources, adds them to their ``Z`` row and applies the activation.

``Networks`` keeps the trainable parameters in the genome's own slot order (``conn_weight (P, C)``,
``node_bias (P, N)``, ``node_response (P, N)``) next to integer index arrays; the dense matrices are built
inside the traced function, so gradients with respect to those fields map one to one onto genome slots
(disabled or empty slots get zero gradient). Swap parameters with :func:`with_parameters`; to write them
back, put ``np.asarray(nets.conn_weight)`` (and ``node_bias``, ``node_response``) into the population's
arrays of the same name (``jaxneat.neat.replace_parameters`` does so for chosen genomes of a run): slots
without effect were never changed by a gradient step, so they keep the population's values.

Every array shape depends only on the population size, the genomes' capacities and bucketed maxima (hidden
nodes, depth, level width, level fan-in; see :func:`bucket`), so a new generation or seed with the same
shapes reuses the compiled code.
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


@functools.partial(
    jax.tree_util.register_dataclass,
    data_fields=[
        "conn_weight", "node_bias", "node_response", "conn_row", "conn_col", "conn_in_gemm",
        "node_mask", "node_act", "level_node", "edge_conn", "edge_src", "edge_tgt", "edge_mask", "out_src",
    ],
    meta_fields=["num_inputs", "num_fixed_inputs", "activations"],
)
@dataclasses.dataclass(frozen=True)
class Networks:
    """Compiled networks of P genomes (every array field has the leading genome axis P).

    K non-input positions per genome: compiled position ``k`` is genome node slot ``num_fixed_inputs + k``
    (outputs are ``k < num_outputs``). A genome's local value buffer has K depth-1 positions followed by
    ``Lh`` level blocks of T positions (level ``l`` holds the nodes of depth ``l + 2``).
    """

    # Parameters, in the genome's slot order.
    conn_weight: jax.Array  # (P, C) float32
    node_bias: jax.Array  # (P, N) float32
    node_response: jax.Array  # (P, N) float32
    # Connections fed by an input or the bias node: row of the input GEMM and target position.
    conn_row: jax.Array  # (P, C) int32, input index (bias node: num_inputs)
    conn_col: jax.Array  # (P, C) int32, compiled position k of the target
    conn_in_gemm: jax.Array  # (P, C) bool, enabled, valid and fed by an input or the bias node
    node_mask: jax.Array  # (P, K) bool, position k holds a valid node
    node_act: jax.Array  # (P, K) int32, activation index
    # Level blocks for nodes of depth >= 2 and the connections from non-input nodes into them.
    level_node: jax.Array  # (P, Lh, T) int32, compiled position of the j-th node of the level
    edge_conn: jax.Array  # (P, Lh, E) int32, connection slot
    edge_src: jax.Array  # (P, Lh, E) int32, source position in the local value buffer
    edge_tgt: jax.Array  # (P, Lh, E) int32, index j of the target in the level block
    edge_mask: jax.Array  # (P, Lh, E) bool
    out_src: jax.Array  # (P, O) int32, position of each output in the local value buffer
    num_inputs: int  # I, the length of x
    num_fixed_inputs: int  # I plus 1 if the layout has a bias node
    activations: tuple[int, ...]  # activation indices the compiled code handles

    @property
    def size(self) -> int:
        return self.conn_weight.shape[0]

    @property
    def num_outputs(self) -> int:
        return self.out_src.shape[-1]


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


def _rank_in_groups(group: np.ndarray) -> np.ndarray:
    """0-based rank of each element among the elements with the same (sorted-stable) group key."""
    order = np.argsort(group, kind="stable")
    sorted_group = group[order]
    starts = np.flatnonzero(np.r_[True, sorted_group[1:] != sorted_group[:-1]])
    counts = np.diff(np.r_[starts, len(group)])
    rank_sorted = np.arange(len(group)) - np.repeat(starts, counts)
    rank = np.empty_like(rank_sorted)
    rank[order] = rank_sorted
    return rank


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


def _bucket_sizes(nets: Networks) -> tuple[int, int, int, int]:
    """(K, Lh, T, E) of compiled networks."""
    _, K = nets.node_mask.shape
    _, Lh, T = nets.level_node.shape
    return K, Lh, T, nets.edge_conn.shape[2]


def compile_networks(population: Population, activations: Sequence[int | str] | None = None,
                     grow_from: Networks | None = None) -> Networks:
    """Compile every genome of ``population`` for the device (NumPy topology analysis, then transfer).

    ``grow_from``: the previous generation's ``Networks``; the bucketed sizes (hidden positions, levels,
    level width, level fan-in) are then at least its sizes, so within a run the shapes only grow and the
    compiled code is reused until a bucket is outgrown (and across seeds, which grow through the same
    buckets).

    ``activations``: the activation functions (indices or names) the compiled code must handle. The default,
    the whole table, is always correct and never changes between generations, but evaluates every function
    for every node; pass the run's fixed set of activation options (e.g. the config's) for speed. It is part
    of the compiled code's identity, so keep it the same across generations. A node using an activation
    outside the set is an error.

    Raises ``ValueError`` naming the genome for a malformed layout, a connection to a missing node or into an
    input, or a cycle among the enabled connections.
    """
    P, N = population.node_id.shape
    C = population.conn_in.shape[1]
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

    edge_genome, edge_slot = np.nonzero(active)
    src_flat = edge_genome * N + in_slot[edge_genome, edge_slot]
    dst_flat = edge_genome * N + out_slot[edge_genome, edge_slot]
    depth = _depths(fed, src_flat, dst_flat, edge_genome, (P, N))

    # Non-input positions per genome: outputs then hidden slots, up to the last valid slot (bucketed).
    last_slot = np.where(population.node_valid, np.arange(N), -1).max(axis=1)
    floor = _bucket_sizes(grow_from) if grow_from is not None else (0, 0, 0, 0)
    K = n_out + min(max(bucket(int(last_slot.max()) + 1 - (n_src + n_out)), floor[0] - n_out),
                    N - n_src - n_out)
    max_depth = int(depth.max())
    Lh = max(bucket(max_depth - 1), floor[1])

    # Level blocks: every node of depth >= 2, ranked within its (genome, level).
    deep_p, deep_slot = np.nonzero(depth >= 2)
    deep_level = depth[deep_p, deep_slot] - 2
    deep_rank = _rank_in_groups(deep_p * (max_depth + 1) + deep_level)
    T = max(bucket(int(deep_rank.max(initial=-1)) + 1), floor[2])
    node_rank = np.zeros((P, N), np.int64)
    node_rank[deep_p, deep_slot] = deep_rank
    block_pos = np.zeros((P, N), np.int64)  # position of a node in the local value buffer
    block_pos[:, n_src:] = np.arange(N - n_src)
    block_pos[deep_p, deep_slot] = K + deep_level * T + deep_rank
    level_node = np.zeros((P, Lh, T), np.int32)
    level_node[deep_p, deep_level, deep_rank] = deep_slot - n_src

    # Connections from non-input nodes, ranked within the (genome, level) of their target.
    src_slot_e = in_slot[edge_genome, edge_slot]
    dst_slot_e = out_slot[edge_genome, edge_slot]
    inner = src_slot_e >= n_src
    e_p, e_c = edge_genome[inner], edge_slot[inner]
    e_level = depth[e_p, dst_slot_e[inner]] - 2
    e_rank = _rank_in_groups(e_p * (max_depth + 1) + e_level)
    E = max(bucket(int(e_rank.max(initial=-1)) + 1), floor[3])
    edge_conn = np.zeros((P, Lh, E), np.int32)
    edge_src = np.zeros((P, Lh, E), np.int32)
    edge_tgt = np.zeros((P, Lh, E), np.int32)
    edge_mask = np.zeros((P, Lh, E), bool)
    edge_conn[e_p, e_level, e_rank] = e_c
    edge_src[e_p, e_level, e_rank] = block_pos[e_p, src_slot_e[inner]]
    edge_tgt[e_p, e_level, e_rank] = node_rank[e_p, dst_slot_e[inner]]
    edge_mask[e_p, e_level, e_rank] = True

    conn_in_gemm = active & (in_slot < n_src)
    conn_row = np.where(conn_in_gemm, in_slot, 0)
    conn_col = np.where(conn_in_gemm, out_slot - n_src, 0)

    node_slots = slice(n_src, n_src + K)
    device = jnp.asarray
    return Networks(
        conn_weight=device(population.conn_weight, jnp.float32),
        node_bias=device(population.node_bias, jnp.float32),
        node_response=device(population.node_response, jnp.float32),
        conn_row=device(conn_row, jnp.int32),
        conn_col=device(conn_col, jnp.int32),
        conn_in_gemm=device(conn_in_gemm),
        node_mask=device(fed[:, node_slots]),
        node_act=device(population.node_activation[:, node_slots], jnp.int32),
        level_node=device(level_node),
        edge_conn=device(edge_conn),
        edge_src=device(edge_src),
        edge_tgt=device(edge_tgt),
        edge_mask=device(edge_mask),
        out_src=device(block_pos[:, n_src:n_src + n_out], jnp.int32),
        num_inputs=n_in,
        num_fixed_inputs=n_src,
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


# --------------------------------------------------------------------------------------------------------
# Device side
# --------------------------------------------------------------------------------------------------------


class _Dense(NamedTuple):
    """Population-wide evaluation arrays built from ``Networks`` inside the traced function."""

    w_in: jax.Array  # (P*K, I+1): input GEMM, last column = bias node weights + node biases
    act: jax.Array  # (P*K,) activation index of every Z row
    level_rows: jax.Array  # (Lh, P*T) Z row of every level-block node
    level_act: jax.Array  # (Lh, P*T)
    edge_src: jax.Array  # (Lh, P*E) value-buffer row of the source (the zero row for padding)
    edge_tgt: jax.Array  # (Lh, P*E) level-block row of the target
    edge_w: jax.Array  # (Lh, P*E) response-scaled weight (0 for padding)
    out_rows: jax.Array  # (P*O,) value-buffer row of every output


def _activate(z, act, activations):
    """Row r of ``z`` (rows, S) through activation ``act[r]``, for the static set ``activations``."""
    out = ACTIVATION_FUNCTIONS[activations[-1]](z)
    for a in activations[:-1]:
        out = jnp.where(act[:, None] == a, ACTIVATION_FUNCTIONS[a](z), out)
    return out


def _dense(nets: Networks) -> _Dense:
    P, K = nets.node_mask.shape
    _, Lh, T = nets.level_node.shape
    E = nets.edge_conn.shape[2]
    first = nets.num_fixed_inputs
    genome = jnp.arange(P)[:, None]
    response = jnp.where(nets.node_mask, nets.node_response[:, first:first + K], 0.0)
    bias = jnp.where(nets.node_mask, nets.node_bias[:, first:first + K], 0.0)
    w = jnp.where(nets.conn_in_gemm, nets.conn_weight * response[genome, nets.conn_col], 0.0)
    w_in = jnp.zeros((P, K, nets.num_inputs + 1), jnp.float32)
    w_in = w_in.at[genome, nets.conn_col, nets.conn_row].add(w)
    w_in = w_in.at[:, :, nets.num_inputs].add(bias)

    def buffer_row(local, genome):
        """Local value-buffer position -> row of the population's value buffer."""
        if T == 0:
            return genome * K + local
        level, j = jnp.divmod(local - K, T)
        return jnp.where(local < K, genome * K + local, P * K + level * (P * T) + genome * T + j)

    zero_row = P * K + Lh * P * T
    g3 = genome[:, :, None]
    target = jnp.take_along_axis(nets.level_node, nets.edge_tgt, axis=2)
    edge_w = jnp.where(nets.edge_mask,
                       jnp.take_along_axis(nets.conn_weight, nets.edge_conn.reshape(P, -1), axis=1
                                           ).reshape(P, Lh, E) * response[g3, target], 0.0)
    by_level = lambda a: jnp.swapaxes(a, 0, 1).reshape(Lh, -1)  # (P, Lh, X) -> (Lh, P*X)
    return _Dense(
        w_in=w_in.reshape(P * K, -1),
        act=nets.node_act.reshape(-1),
        level_rows=by_level(g3 * K + nets.level_node),
        level_act=by_level(nets.node_act[g3, nets.level_node]),
        edge_src=by_level(jnp.where(nets.edge_mask, buffer_row(nets.edge_src, g3), zero_row)),
        edge_tgt=by_level(g3 * T + nets.edge_tgt),
        edge_w=by_level(edge_w),
        out_rows=buffer_row(nets.out_src, genome).reshape(-1),
    )


def _evaluate_chunk(nets: Networks, dense: _Dense, x_t: jax.Array) -> jax.Array:
    """Outputs (P, O, S) of every genome for one chunk ``x_t`` (I+1, S) whose last row is ones."""
    P, K = nets.node_mask.shape
    _, Lh, T = nets.level_node.shape
    S = x_t.shape[1]
    z = dense.w_in @ x_t
    values = _activate(z, dense.act, nets.activations)
    if Lh == 0:  # every node has depth 1 and the outputs are the first K positions
        return values.reshape(P, K, S)[:, :nets.num_outputs]
    values = jnp.concatenate([values, jnp.zeros((Lh * P * T + 1, S), values.dtype)])

    def level(values, per_level):
        index, rows, act, src, tgt, w = per_level
        pre = z[rows] + jax.ops.segment_sum(w[:, None] * values[src], tgt, num_segments=P * T)
        block = _activate(pre, act, nets.activations)
        return jax.lax.dynamic_update_slice(values, block, (P * K + index * (P * T), 0)), None

    values, _ = jax.lax.scan(level, values, (jnp.arange(Lh), dense.level_rows, dense.level_act,
                                             dense.edge_src, dense.edge_tgt, dense.edge_w))
    return values[dense.out_rows].reshape(P, nets.num_outputs, S)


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


@functools.partial(jax.jit, static_argnames=("chunk_size",))
def forward_population(nets: Networks, x, chunk_size: int | None = None) -> jax.Array:
    """Every genome on the same inputs: x (batch, I) -> (P, batch, O); x (I,) -> (P, O).

    ``chunk_size`` evaluates the batch in chunks of that many samples (default: one chunk), which bounds
    the working memory; the result is the same.
    """
    x = jnp.asarray(x, jnp.float32)
    single = x.ndim == 1
    x_t, _ = _sample_chunks(nets, x[None] if single else x, chunk_size)
    dense = _dense(nets)
    if x_t.shape[0] == 1:
        out = _evaluate_chunk(nets, dense, x_t[0])[None]
    else:
        out = jax.lax.map(lambda chunk: _evaluate_chunk(nets, dense, chunk), x_t)
    n, P, O, S_chunk = out.shape
    out = out.transpose(1, 0, 3, 2).reshape(P, n * S_chunk, O)
    return out[:, 0] if single else out[:, :x.shape[0]]


@jax.jit
def forward(net: Networks, x) -> jax.Array:
    """One genome (``Networks`` without the leading axis): x (I,) -> (O,), x (batch, I) -> (batch, O)."""
    return forward_population(jax.tree.map(lambda a: a[None], net), x)[0]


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
    dense = _dense(nets)
    per_genome = jax.vmap(jax.vmap(loss_fn, in_axes=(1, 0)), in_axes=(0, None))

    def body(total, chunk_inputs):
        x_chunk, y_chunk, real = chunk_inputs
        losses = per_genome(_evaluate_chunk(nets, dense, x_chunk), y_chunk)
        if losses.shape != (nets.size, chunk):
            raise ValueError(f"loss_fn must return a scalar per sample; got shape {losses.shape[2:]}")
        return total + jnp.sum(jnp.where(real, losses, 0.0), axis=1), None

    total, _ = jax.lax.scan(body, jnp.zeros(nets.size, jnp.float32), (x_t, y_chunks, mask))
    return total

"""Feed-forward evaluation of NEAT genomes: host compile (NumPy) and jitted population forward (JAX).

Node semantics follow neat-python's feed-forward network (Stanley & Miikkulainen 2002 for NEAT itself):
an input node takes its value from ``x``, the bias node (if the genome layout has one) is 1, and every hidden
or output node is ``activation(bias + response * sum(weight * value_in))`` over its enabled, valid incoming
connections; a node with no such connection gives ``activation(bias)``.

Host side, once per generation, :func:`compile_networks` reads every genome's topology and computes each
node's depth (longest path from the inputs; 1 for a node fed only by inputs or by nothing), so the device
runs only as many steps as the population's deepest network. ``forward_population`` then works per chunk of
samples, with the samples on the minor axis so that every gather moves a contiguous row of samples:

1. The input GEMM: every connection fed by an input or the bias node, plus the node biases, is a row of
   ``W_in (P*K, I+1)`` (K = node capacity minus the inputs) times ``[x; 1] (I+1, S)``. In NEAT networks most
   connections come from the inputs, so this is most of the work; only the rows that are needed are
   multiplied: the outputs, the sources and the level nodes below.
2. Only nodes that feed another node need a value inside the network: the depth-1 ones ("sources") are
   activated straight from their GEMM row, the deeper ones ("level nodes") one ``lax.scan`` step per level,
   each step gathering the values of their non-input sources.
3. Every output is ``activation(its GEMM row + its connections from non-input nodes)`` in one final step.

The host packs the sources, each level's nodes and connections, and the connections into outputs of all
genomes into population-wide lists, so padding follows the population's totals rather than its widest
genome. A level node may sit anywhere between its depth and the latest level its consumers allow; the host
spreads them so that the levels' lists (which share one size) are about equally long.
``forward`` (one genome, e.g. under ``jax.vmap``) evaluates instead every connection from a non-input node
once per depth step (Jacobi sweeps over the genome's own slots): simpler, independent of the packing, and
what the tests compare the packed lists against.

``Networks`` keeps the trainable parameters in the genome's own slot order (``conn_weight (P, C)``,
``node_bias (P, N)``, ``node_response (P, N)``); everything the device builds from them (weight matrices,
packed weights) is built inside the traced function, so gradients with respect to those fields map one to
one onto genome slots, and disabled or empty slots get zero gradient. Swap parameters with
:func:`with_parameters`; to write them back, put ``np.asarray(nets.conn_weight)`` (and ``node_bias``,
``node_response``) into the population's arrays of the same name (``jaxneat.neat.replace_parameters`` does so
for chosen genomes of a run): slots without effect are never changed by a gradient step.

Compiled code is reused across generations and seeds: array shapes and static fields depend only on P, the
capacities N and C, the activation set, the number of levels (a power of two, at least 2) and the packed
list sizes (a few values per order of magnitude, at least 256: :func:`list_size`). Pass the previous
generation as ``grow_from`` and they only grow during a run.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable, Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxneat.activations import ACTIVATION_FUNCTIONS, ACTIVATION_NAMES, activation_index, apply_activation
from jaxneat.genome import NODE_BIAS, NODE_HIDDEN, NODE_INPUT, NODE_OUTPUT, Population
from jaxneat.graph import longest_paths

__all__ = [
    "Networks",
    "bucket",
    "compile_networks",
    "forward",
    "forward_population",
    "list_size",
    "node_depths",
    "population_loss",
    "with_parameters",
]


class Levels(NamedTuple):
    """Packed lists of the depth levels: each level's nodes, and the connections from non-input nodes into
    them; stored (P, levels, width) and read as (levels, list size) (see ``PackedLists``)."""

    z_row: jax.Array  # Z row of the node (genome * K + position)
    act: jax.Array  # its activation index
    src: jax.Array  # pool row of the connection's source (the zero row for padding)
    tgt: jax.Array  # entry of the connection's target in the level's list, ascending
    conn: jax.Array  # flat connection slot (genome * C + slot), -1 for padding
    resp: jax.Array  # flat position of the target (genome * K + position), for its response


class PackedLists(NamedTuple):
    """Population-wide lists (genome-major), stored with the genome axis first so that ``Networks`` slices
    and vmaps like every other field: a list of size n is stored as (P, ceil(n / P)) and read back as its
    first n entries. The value pool of one sample chunk holds the sources, the levels and a row of zeros."""

    source_z_row: jax.Array  # Z row of every depth-1 node that feeds another node
    source_act: jax.Array
    levels: Levels
    final_src: jax.Array  # connections from non-input nodes into outputs: source pool row
    final_tgt: jax.Array  # output row (genome * O + output), ascending
    final_conn: jax.Array  # flat connection slot, -1 for padding
    final_resp: jax.Array  # flat position of the output


@functools.partial(
    jax.tree_util.register_dataclass,
    data_fields=["conn_weight", "node_bias", "node_response", "conn_row", "conn_col", "conn_in_gemm",
                 "conn_src", "conn_inner", "node_mask", "node_act", "packed"],
    meta_fields=["num_inputs", "num_fixed_inputs", "num_outputs", "levels", "list_sizes", "activations"],
)
@dataclasses.dataclass(frozen=True)
class Networks:
    """Compiled networks of P genomes (every array has the leading genome axis P).

    Compiled position ``k`` (0 .. K-1, K = N - num_fixed_inputs) is genome node slot
    ``num_fixed_inputs + k``; outputs are the first ``num_outputs`` positions.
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
    packed: PackedLists  # the population-wide lists of forward_population
    num_inputs: int  # I, the length of x
    num_fixed_inputs: int  # I, plus 1 if the layout has a bias node
    num_outputs: int  # O
    levels: int  # depth levels of nodes that feed other nodes, below the first (rounded up, at least 2)
    list_sizes: tuple[int, int, int, int]  # packed sizes: sources, level nodes and connections, output conns
    activations: tuple[int, ...]  # activation indices the compiled code handles

    @property
    def size(self) -> int:
        return self.conn_weight.shape[0]

    def _sizes(self) -> tuple[int, ...]:
        """(levels, list sizes): what ``grow_from`` keeps from shrinking."""
        return (self.levels, *self.list_sizes)


def bucket(n: int) -> int:
    """``n`` rounded up to a power of two (0 stays 0)."""
    return 0 if n <= 0 else 1 << (int(n) - 1).bit_length()


_MIN_LIST = 256  # smallest packed list: the lists of small populations never change size (no recompiles)


def list_size(n: int, size: int) -> int:
    """Size of a packed list of ``n`` elements for a population of ``size``: the first of ``size`` / 8, / 4,
    / 2, ``size`` times 1, 2, 4, 6, 8, 12, 16, 24, ... that holds ``n`` and 256. So it takes few distinct
    values in a run, and large lists (where the work is) are at most 1.5 times (below 4 ``size``: 2 times)
    longer than needed. Lists are never empty, so the first hidden node does not change the shapes."""
    n = max(int(n), _MIN_LIST)
    for fraction in (8, 4, 2):
        if n <= -(-size // fraction):
            return -(-size // fraction)
    multiple = bucket(-(-n // size))
    if multiple >= 8 and n <= size * multiple * 3 // 4:
        multiple = multiple * 3 // 4
    return size * multiple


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
            raise ValueError(f"genome {bad[0]}: fixed node slots 0..{n_fixed - 1} ({name}) differ from "
                             "genome 0")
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


def _spread_levels(P: int, N: int, depth: np.ndarray, is_level: np.ndarray, src: np.ndarray,
                   dst: np.ndarray, levels: int) -> np.ndarray:
    """Level (0 .. levels-1) of every level node (P, N), between its earliest (depth - 2) and its latest
    (``levels`` - 1 - the longest path to a node feeding no level node), so that the population's level
    lists, which all get the size of the largest, are about equally long.

    Genome p takes the fraction f_p (spread over [0, 1) by the golden ratio) of the way from earliest to
    latest + 1, rounded down: along a connection u -> v both bounds grow by at least one, so the level
    does too.
    """
    genome = np.arange(P)[:, None]
    height = longest_paths(np.zeros((P, N), np.int64), dst, src, dst // N)
    earliest, latest = depth - 2, levels - 1 - height
    scale = 64
    f = (genome * 40503 % 65536) * scale // 65536  # golden-ratio fractions of the scale, exact integers
    return np.where(is_level, earliest + (latest + 1 - earliest) * f // scale, 0)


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


def _fed(population: Population) -> np.ndarray:
    """(P, N) valid hidden and output nodes: the nodes with a computed value."""
    kind = population.node_kind
    return population.node_valid & ((kind == NODE_HIDDEN) | (kind == NODE_OUTPUT))


def _topology(population: Population, fed: np.ndarray, n_src: int):
    """Enabled valid connections (P, C), their in/out node slots, and every node's depth (P, N)."""
    P, N = population.node_id.shape
    active = population.conn_valid & population.conn_enabled
    in_slot, out_slot = _connection_slots(population, active)
    into_source = active & (out_slot < n_src)
    if into_source.any():
        p, c = np.argwhere(into_source)[0]
        raise ValueError(f"genome {p}: enabled connection slot {c} ends in an input or bias node")
    a_p, a_c = np.nonzero(active)
    depth = longest_paths(fed, a_p * N + in_slot[a_p, a_c], a_p * N + out_slot[a_p, a_c], a_p)
    return active, in_slot, out_slot, depth


def node_depths(population: Population) -> np.ndarray:
    """(P, N) depth of every node: 0 for inputs, the bias node and empty slots; for the others 1 + the
    deepest node feeding them through an enabled connection (1 if none does). The deepest genome has
    ``node_depths(population).max()`` layers; ``ValueError`` for a cycle, as ``compile_networks``."""
    n_in, n_bias, _ = _fixed_layout(population)
    return _topology(population, _fed(population), n_in + n_bias)[3]


def compile_networks(population: Population, activations: Sequence[int | str] | None = None,
                     grow_from: Networks | None = None) -> Networks:
    """Compile every genome of ``population`` for the device (NumPy topology analysis, then transfer).

    ``activations``: the activation functions (indices or names) the compiled code must handle. The default,
    the whole table, is always correct and never changes between generations, but evaluates every function
    for every node; pass the run's fixed set of activation options (e.g. the config's) for speed. It is part
    of the compiled code's identity, so keep it the same across generations. A node using an activation
    outside the set is an error.

    ``grow_from``: the previous generation's ``Networks``; the number of levels and the packed list sizes are
    then at least its own, so within a run they only grow and the compiled code is reused until a size is
    outgrown (runs of other seeds grow through the same sizes and reuse it too).

    Raises ``ValueError`` naming the genome for a malformed layout, a connection to a missing node or into an
    input, or a cycle among the enabled connections.
    """
    P, N = population.node_id.shape
    C = population.conn_in.shape[1]
    n_in, n_bias, n_out = _fixed_layout(population)
    n_src = n_in + n_bias  # slots whose value is given: inputs, then the bias node
    K = N - n_src
    fed = _fed(population)
    activations_used = _resolve_activations(population, fed, activations)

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
    v_p, v_c, v_src, v_dst = e_p[into_level], e_c[into_level], e_src[into_level], e_dst[into_level]
    f_p, f_c, f_src, f_dst = e_p[into_output], e_c[into_output], e_src[into_output], e_dst[into_output]

    floor = grow_from._sizes() if grow_from is not None else (0,) * 5
    levels = max(bucket(int(depth[l_p, l_slot].max(initial=1)) - 1), 2, floor[0])  # 2, 4, 8, ...
    level = _spread_levels(P, N, depth, is_level, v_p * N + v_src, v_p * N + v_dst, levels)
    l_level, v_level = level[l_p, l_slot], level[v_p, v_dst]
    per_level = lambda lv: int(np.bincount(lv, minlength=1).max())
    n_sources, n_level, n_conns, n_final = (
        max(list_size(n, P), f) for n, f in zip((len(s_p), per_level(l_level), per_level(v_level), len(f_p)),
                                                floor[1:]))

    # Entries in the packed lists (genome-major) and rows of the value pool.
    position = lambda slot: slot - n_src
    s_entry = np.arange(len(s_p))  # np.nonzero is genome-major already
    l_entry = _rank_in_groups(l_level, key=l_p * N + l_slot)
    zero_row = n_sources + levels * n_level
    pool_row = np.zeros((P, N), np.int64)
    pool_row[s_p, s_slot] = s_entry
    pool_row[l_p, l_slot] = n_sources + l_level * n_level + l_entry
    entry = np.zeros((P, N), np.int64)
    entry[l_p, l_slot] = l_entry
    v_entry = _rank_in_groups(v_level, key=entry[v_p, v_dst])
    f_row = f_p * n_out + position(f_dst)
    f_entry = _rank_in_groups(np.zeros_like(f_p), key=f_row)

    def packed_list(size, entries, values, fill, level=None):
        """Genome-first storage (P, [levels,] ceil(size / P)) of the list(s) holding ``values`` at
        ``entries`` (of their ``level``'s list)."""
        width = -(-size // P)
        if level is None:
            out = np.full(P * width, fill, np.int64)
            out[entries] = values
            return out.reshape(P, width)
        out = np.full((levels, P * width), fill, np.int64)
        out[level, entries] = values
        return out.reshape(levels, P, width).transpose(1, 0, 2)

    node = lambda values, fill: packed_list(n_level, l_entry, values, fill, l_level)
    conn = lambda values, fill: packed_list(n_conns, v_entry, values, fill, v_level)
    final = lambda values, fill: packed_list(n_final, f_entry, values, fill)
    packed = PackedLists(
        source_z_row=packed_list(n_sources, s_entry, s_p * K + position(s_slot), 0),
        source_act=packed_list(n_sources, s_entry, population.node_activation[s_p, s_slot], 0),
        levels=Levels(
            z_row=node(l_p * K + position(l_slot), 0),
            act=node(population.node_activation[l_p, l_slot], 0),
            src=conn(pool_row[v_p, v_src], zero_row),
            tgt=conn(entry[v_p, v_dst], max(n_level - 1, 0)),
            conn=conn(v_p * C + v_c, -1),
            resp=conn(v_p * K + position(v_dst), 0),
        ),
        final_src=final(pool_row[f_p, f_src], zero_row),
        final_tgt=final(f_row, P * n_out - 1),
        final_conn=final(f_p * C + f_c, -1),
        final_resp=final(f_p * K + position(f_dst), 0),
    )
    conn_in_gemm = active & (in_slot < n_src)
    arrays = dict(
        conn_weight=population.conn_weight.astype(np.float32),
        node_bias=population.node_bias.astype(np.float32),
        node_response=population.node_response.astype(np.float32),
        conn_row=np.where(conn_in_gemm, in_slot, 0),
        conn_col=np.where(active, position(out_slot), 0),
        conn_in_gemm=conn_in_gemm,
        conn_src=np.where(inner, position(in_slot), 0),
        conn_inner=inner,
        node_mask=fed[:, n_src:],
        node_act=population.node_activation[:, n_src:],
        packed=packed,
    )
    as_device = lambda a: np.ascontiguousarray(a, np.int32 if a.dtype.kind in "iu" else a.dtype)
    return Networks(
        **jax.device_put(jax.tree.map(as_device, arrays)),
        num_inputs=n_in,
        num_fixed_inputs=n_src,
        num_outputs=n_out,
        levels=levels,
        list_sizes=(n_sources, n_level, n_conns, n_final),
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


def _activate(z, act, activations):
    """Row r of ``z`` (rows, ...) through activation ``act[r]``, for the static set ``activations``."""
    return apply_activation(act.reshape(act.shape + (1,) * (z.ndim - act.ndim)), z, activations)


def _node_terms(nets: Networks):
    """Response and bias (P, K) of every compiled position, zero where no valid node is."""
    first = nets.num_fixed_inputs
    response = jnp.where(nets.node_mask, nets.node_response[..., first:], 0.0)
    return response, jnp.where(nets.node_mask, nets.node_bias[..., first:], 0.0)


def _input_weights(nets: Networks, response, bias):
    """W_in (P, K, I+1) of every genome: response-scaled weights from the inputs and the bias node, and the
    node biases in the last column."""
    P, K = nets.node_mask.shape
    genome = jnp.arange(P)[:, None]
    w = jnp.where(nets.conn_in_gemm, nets.conn_weight * jnp.take_along_axis(response, nets.conn_col, 1), 0.0)
    w_in = jnp.zeros((P, K, nets.num_inputs + 1), jnp.float32).at[genome, nets.conn_col, nets.conn_row].add(w)
    return w_in + bias[:, :, None] * (jnp.arange(nets.num_inputs + 1) == nets.num_inputs)


def _unpack(a, size: int):
    """Stored packed list(s) -> the first ``size`` entries: (P, w) -> (size,); (P, L, w) -> (L, size)."""
    flat = a.reshape(-1) if a.ndim == 2 else jnp.swapaxes(a, 0, 1).reshape(a.shape[1], a.shape[0] * a.shape[2])
    return flat[..., :size]


class _LevelArrays(NamedTuple):
    """``Levels`` as lists (levels, size), the connections' response-scaled weights in place of their slots."""

    z_row: jax.Array
    act: jax.Array
    src: jax.Array
    tgt: jax.Array
    w: jax.Array  # 0 for padding


class _Dense(NamedTuple):
    """Evaluation arrays of ``forward_population``, built inside the traced function. Only the rows of the
    input GEMM that are needed are computed: the outputs, the sources and the level nodes."""

    w_in: jax.Array  # (P, K, I+1): every position (for per-genome inputs)
    w_out: jax.Array  # (P*O, I+1)
    w_source: jax.Array  # (sources, I+1)
    w_level: jax.Array  # (levels * level nodes, I+1)
    source_z_row: jax.Array  # (sources,) genome * K + position
    source_act: jax.Array
    levels: _LevelArrays
    final_src: jax.Array
    final_tgt: jax.Array
    final_w: jax.Array
    out_act: jax.Array  # (P*O,)


def _population_dense(nets: Networks) -> _Dense:
    P, K = nets.node_mask.shape
    response, bias = _node_terms(nets)
    flat_weight, flat_response = nets.conn_weight.reshape(-1), response.reshape(-1)
    n_sources, n_level, n_conns, n_final = nets.list_sizes

    def weights(conn, resp):
        w = flat_weight[jnp.clip(conn, 0, flat_weight.size - 1)] * flat_response[resp]
        return jnp.where(conn >= 0, w, 0.0)

    p = nets.packed
    lv = Levels(*(_unpack(a, size) for a, size in zip(p.levels, (n_level, n_level) + (n_conns,) * 4)))
    w_in = _input_weights(nets, response, bias)
    rows = w_in.reshape(P * K, -1)
    source_z_row = _unpack(p.source_z_row, n_sources)
    return _Dense(
        w_in=w_in,
        w_out=w_in[:, :nets.num_outputs].reshape(-1, w_in.shape[2]),
        w_source=rows[source_z_row],
        w_level=rows[lv.z_row.reshape(-1)],
        source_z_row=source_z_row,
        source_act=_unpack(p.source_act, n_sources),
        levels=_LevelArrays(lv.z_row, lv.act, lv.src, lv.tgt, weights(lv.conn, lv.resp)),
        final_src=_unpack(p.final_src, n_final),
        final_tgt=_unpack(p.final_tgt, n_final),
        final_w=weights(_unpack(p.final_conn, n_final), _unpack(p.final_resp, n_final)),
        out_act=nets.node_act[:, :nets.num_outputs].reshape(-1),
    )


def _input_terms(nets: Networks, dense: _Dense, x_t):
    """Input-GEMM rows of one chunk (samples last) for the outputs (P*O, S), the sources and the level nodes
    (levels, level nodes, S). Shared inputs x_t (I+1, S): one GEMM per kind of row, computing only needed
    rows (slicing one large GEMM result is much slower on the CPU backend). Per-genome inputs x_t
    (P, I+1, S): one batched GEMM over every position, then gathers."""
    lv = dense.levels
    if x_t.ndim == 2:
        return dense.w_out @ x_t, dense.w_source @ x_t, (dense.w_level @ x_t).reshape(*lv.z_row.shape, -1)
    P, K = nets.node_mask.shape
    z = jnp.einsum("pki,pis->pks", dense.w_in, x_t)
    rows = z.reshape(P * K, -1)
    return z[:, :nets.num_outputs].reshape(-1, z.shape[2]), rows[dense.source_z_row], rows[lv.z_row]


def _population_chunk(nets: Networks, dense: _Dense, x_t) -> jax.Array:
    """Outputs (P, O, S) of every genome for one chunk of samples (see ``_input_terms``)."""
    P, O = nets.size, nets.num_outputs
    n_sources, n_level, _, _ = nets.list_sizes
    out, z_source, z_level = _input_terms(nets, dense, x_t)
    S = out.shape[1]
    pool = jnp.concatenate([_activate(z_source, dense.source_act, nets.activations),
                            jnp.zeros((nets.levels * n_level + 1, S), out.dtype)])

    def level(pool, per_level):
        start, z, act, src, tgt, w = per_level
        pre = z + jax.ops.segment_sum(w[:, None] * pool[src], tgt, num_segments=n_level, indices_are_sorted=True)
        # The barrier keeps the block out of the update's fusion, so the pool is updated in place.
        block = jax.lax.optimization_barrier(_activate(pre, act, nets.activations))
        return jax.lax.dynamic_update_slice(pool, block, (start, 0)), None

    lv = dense.levels
    starts = n_sources + n_level * jnp.arange(nets.levels)
    pool, _ = jax.lax.scan(level, pool, (starts, z_level, lv.act, lv.src, lv.tgt, lv.w))
    out = out + jax.ops.segment_sum(dense.final_w[:, None] * pool[dense.final_src], dense.final_tgt,
                                    num_segments=P * O, indices_are_sorted=True)
    return _activate(out, dense.out_act, nets.activations).reshape(P, O, S)


def _chunks(x, num_inputs: int, chunk_size: int | None, leading: tuple[int, ...] = ()):
    """x (S, I) or (P, S, I) -> chunks (n, [P,] I+1, chunk) with a ones row, and the (n, chunk) mask of
    real samples (the last chunk is padded by repeating the last sample)."""
    x = jnp.asarray(x, jnp.float32)
    if x.ndim != len(leading) + 2 or x.shape[:len(leading)] != leading or x.shape[-1] != num_inputs:
        expected = ", ".join(map(str, (*leading, "batch", num_inputs)))
        raise ValueError(f"x has shape {x.shape}, expected ({expected})")
    S = x.shape[-2]
    chunk = S if chunk_size is None else min(int(chunk_size), S)
    if chunk < 1:
        raise ValueError(f"chunk_size must be >= 1 and x must hold samples; got {chunk_size} and {S} samples")
    n = -(-S // chunk)
    pad = [(0, 0)] * len(leading) + [(0, n * chunk - S), (0, 0)]
    x = jnp.pad(x, pad, mode="edge")
    x = jnp.concatenate([x, jnp.ones(x.shape[:-1] + (1,), x.dtype)], axis=-1)
    x = x.reshape(*leading, n, chunk, num_inputs + 1)
    x = jnp.moveaxis(x, len(leading), 0)  # (n, [P,] chunk, I+1)
    return jnp.swapaxes(x, -1, -2), (jnp.arange(n * chunk) < S).reshape(n, chunk)


@functools.partial(jax.jit, static_argnames=("chunk_size",))
def forward_population(nets: Networks, x, chunk_size: int | None = None) -> jax.Array:
    """Every genome on the same inputs: x (batch, I) -> (P, batch, O), x (I,) -> (P, O); or each genome on
    its own inputs: x (P, batch, I) -> (P, batch, O) (e.g. one simulated arm per genome).

    ``chunk_size`` evaluates the batch in chunks of that many samples (default: one chunk), which bounds
    the working memory; the result is the same.
    """
    x = jnp.asarray(x, jnp.float32)
    single = x.ndim == 1
    leading = (nets.size,) if x.ndim == 3 else ()
    x_t, _ = _chunks(x[None] if single else x, nets.num_inputs, chunk_size, leading)
    dense = _population_dense(nets)
    out = jax.lax.map(lambda chunk: _population_chunk(nets, dense, chunk), x_t)  # (n, P, O, chunk)
    n, P, O, chunk = out.shape
    out = out.transpose(1, 0, 3, 2).reshape(P, n * chunk, O)
    return out[:, 0] if single else out[:, :x.shape[-2]]


@jax.jit
def forward(net: Networks, x) -> jax.Array:
    """One genome (``Networks`` without the leading axis): x (I,) -> (O,), x (batch, I) -> (batch, O).

    Evaluates every connection from a non-input node once per depth step (``levels + 1`` Jacobi sweeps, exact
    for a DAG of that depth) over the genome's own slots; meant for use under ``jax.vmap`` inside user code.
    For many genomes on many samples ``forward_population`` is faster.
    """
    nets = jax.tree.map(lambda a: a[None], net)
    x = jnp.asarray(x, jnp.float32)
    single = x.ndim == 1
    x_t, _ = _chunks(x[None] if single else x, net.num_inputs, None)
    response, bias = _node_terms(nets)
    z = _input_weights(nets, response, bias)[0] @ x_t[0]  # (K, S)
    w = jnp.where(net.conn_inner, net.conn_weight * response[0, net.conn_col], 0.0)

    def sweep(values, _):
        total = jax.ops.segment_sum(w[:, None] * values[net.conn_src], net.conn_col, num_segments=z.shape[0])
        return _activate(z + total, net.node_act, net.activations), None

    values, _ = jax.lax.scan(sweep, _activate(z, net.node_act, net.activations), None, length=net.levels + 1)
    out = values[:net.num_outputs].T
    return out[0] if single else out


@functools.partial(jax.jit, static_argnames=("loss_fn", "chunk_size"))
def population_loss(nets: Networks, x, y, loss_fn: Callable, chunk_size: int = 256) -> jax.Array:
    """Per-genome sum over samples of ``loss_fn(prediction (O,), target)``: (P,), fused and chunked.

    ``x`` is (S, I), shared by all genomes, or (P, S, I), one input set per genome; ``y`` is an array (or
    pytree of arrays) with the samples on its leading axis (after the genome axis if x has one); ``loss_fn``
    maps one sample's prediction and target to a scalar (any per-sample score works: a fitness is a sum
    too). The samples are processed ``chunk_size`` at a time and reduced inside the chunk, so the
    (P, samples, O) outputs never exist at once. Jitted with ``loss_fn`` and ``chunk_size`` static: pass the
    same function object every generation (a module-level function, not a fresh lambda) to reuse the
    compiled code.
    """
    per_genome = jnp.ndim(x) == 3
    leading = (nets.size,) if per_genome else ()
    x_t, mask = _chunks(x, nets.num_inputs, chunk_size, leading)
    n, chunk = mask.shape
    S = jnp.shape(x)[-2]

    def split(leaf):
        leaf = jnp.asarray(leaf)
        if leaf.shape[:len(leading) + 1] != (*leading, S):
            raise ValueError(f"y leaf has shape {leaf.shape}; its leading axes must be {(*leading, S)}")
        pad = [(0, 0)] * len(leading) + [(0, n * chunk - S)] + [(0, 0)] * (leaf.ndim - len(leading) - 1)
        leaf = jnp.pad(leaf, pad, mode="edge").reshape(*leading, n, chunk, *leaf.shape[len(leading) + 1:])
        return jnp.moveaxis(leaf, len(leading), 0)

    y_chunks = jax.tree.map(split, y)
    dense = _population_dense(nets)
    per_sample = jax.vmap(loss_fn, in_axes=(1, 0))  # one genome: (O, chunk) outputs, (chunk, ...) targets
    losses_of = jax.vmap(per_sample, in_axes=(0, 0 if per_genome else None))

    def body(total, chunk_inputs):
        x_chunk, y_chunk, real = chunk_inputs
        losses = losses_of(_population_chunk(nets, dense, x_chunk), y_chunk)
        if losses.shape != (nets.size, chunk):
            raise ValueError(f"loss_fn must return a scalar per sample; got shape {losses.shape[2:]}")
        return total + jnp.sum(jnp.where(real, losses, 0.0), axis=1), None

    total, _ = jax.lax.scan(body, jnp.zeros(nets.size, jnp.float32), (x_t, y_chunks, mask))
    return total

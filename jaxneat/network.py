"""Device side of network evaluation: jitted forward passes over ``Networks`` (built by
``jaxneat.network_build.compile_networks``; node semantics are described there).

``forward_population`` works per chunk of samples, with the samples on the minor axis so that every gather
moves a contiguous row of samples:

1. The input GEMM: every connection fed by an input or the bias node, plus the node biases, is a row of
   ``W_in (P*K, I+1)`` (K = node capacity minus the inputs) times ``[x; 1] (I+1, S)``. In NEAT networks most
   connections come from the inputs, so this is most of the work; only the rows that are needed are
   multiplied: the outputs, the sources and, block by block inside their level, the level nodes.
2. Only nodes that feed another node need a value inside the network, one row each of the value pool: the
   depth-1 ones ("sources") are activated straight from their GEMM row, the deeper ones ("level nodes",
   packed level after level) one level at a time: first every connection into the level's nodes adds
   weight x source value to its target's row, then the level's rows are activated with their GEMM rows.
   The levels run in a while loop over the traced number of levels in use, so a deeper population changes
   no shape; reverse mode differentiates the same steps as a ``lax.scan`` over the depth capacity that
   skips the unused ones (a custom VJP).
3. Every output is ``activation(its GEMM row + its connections from non-input nodes)`` in one final step.

The population-wide lists (the pool rows' nodes, the connections into level nodes, those into outputs) are
built from the per-genome index arrays of ``Networks`` inside the traced function, with the static sizes
of ``Networks.sizes``: one scatter per list places each element's index at its entry, and every field of
the list is then a gather (a scatter costs every element of the (P, C) arrays, most of them unlisted).
Every list is walked a block at a time (``NODE_BLOCK`` nodes, ``CONN_BLOCK`` connections) up to its
entries in use, so its reserved size costs memory but no work.
``forward`` (one genome, e.g. under ``jax.vmap``) evaluates instead every connection from a non-input node
once per depth step (Jacobi sweeps over the genome's own slots, as many as the depth capacity needs):
simpler, it reads none of the list fields, and it is what the tests compare the lists against.

Compiled code is reused across generations, seeds and runs: shapes and static fields depend only on P, the
capacities N and C, the depth capacity and the activation set (``jaxneat.network_build``).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxneat.activations import apply_activation
from jaxneat.network_build import (
    Networks, compile_networks, list_capacities, node_depths, reserved_sizes, with_parameters,
)

__all__ = [
    "Networks",
    "compile_networks",
    "forward",
    "forward_population",
    "list_capacities",
    "node_depths",
    "population_evaluator",
    "population_loss",
    "reserved_sizes",
    "with_parameters",
]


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


# Block sizes of the loops over list entries: a loop runs as many blocks as the population uses, so the
# reserved list sizes cost memory but no work.
NODE_BLOCK = 64
CONN_BLOCK = 256


class _Lists(NamedTuple):
    """The population-wide lists of ``forward_population``, built inside the traced function from the
    per-genome index arrays of ``Networks``. Nodes are listed as pool rows: sources first, then the level
    nodes level after level; connections from non-input nodes into level nodes are listed level after
    level, those into outputs apart. Each list is padded by one block, so that a block never runs past it."""

    w_in: jax.Array  # (P, K, I+1): every position's input-GEMM row (for per-genome inputs)
    w_out: jax.Array  # (P*O, I+1) the outputs' rows
    out_act: jax.Array  # (P*O,)
    z_row: jax.Array  # (rows,) flat position (genome * K + position) of each pool row's node, 0 for padding
    act: jax.Array  # (rows,) activation index of each pool row's node
    w_row: jax.Array  # (rows, I+1) input-GEMM row of each pool row's node
    num_sources: jax.Array  # () sources in use (pool rows 0 .. num_sources - 1)
    node_start: jax.Array  # (L + 1,) first pool row of each level, and the end of the last
    num_levels: jax.Array  # () levels in use
    src: jax.Array  # (level conns,) pool row of the source (the zero row for padding)
    tgt: jax.Array  # (level conns,) pool row of the target
    w: jax.Array  # (level conns,) response-scaled weight, 0 for padding
    conn_start: jax.Array  # (L + 1,) first connection into each level, and the end of the last
    final_src: jax.Array  # (final,) pool row of the source of a connection into an output
    final_tgt: jax.Array  # (final,) genome * O + output
    final_w: jax.Array
    num_final: jax.Array  # () connections into outputs


def _inverse(size: int, entries) -> jax.Array:
    """(size,) for each entry of a list, the flat index of the element ``entries`` (P, M) places there (each
    element's entry, or -1 for none); ``entries.size`` (the padding element of ``_listed``) where none is.
    One scatter per list: its fields are then gathers, far cheaper than a scatter of every element."""
    entries = entries.reshape(-1)
    elements = jnp.arange(entries.size, dtype=jnp.int32)
    return jnp.full(size, entries.size, jnp.int32).at[jnp.where(entries >= 0, entries, size)].set(
        elements, mode="drop")


def _listed(values, inverse, fill):
    """The list of ``values`` (P, M) by ``inverse`` (``_inverse``), ``fill`` at the entries no element fills."""
    return jnp.concatenate([values.reshape(-1), jnp.full(1, fill, values.dtype)])[inverse]


def _ends(level, L: int, first: int):
    """(L + 1,) ``first`` + the entries before each level 0 .. L-1 of a list sorted by level (``level`` -1:
    not listed), then its end."""
    counts = jax.ops.segment_sum(jnp.ones(level.size, jnp.int32), jnp.where(level >= 0, level, L).reshape(-1),
                                 num_segments=L)
    return first + jnp.concatenate([jnp.zeros(1, jnp.int32), jnp.cumsum(counts)])


def _population_lists(nets: Networks) -> _Lists:
    P, K = nets.node_mask.shape
    O = nets.num_outputs
    s = nets.sizes
    L = s.depth_capacity - 1
    rows = s.sources + s.level_nodes + NODE_BLOCK  # pool rows, without the zero row
    response, bias = _node_terms(nets)
    w_in = _input_weights(nets, response, bias)

    position = jnp.arange(P * K, dtype=jnp.int32).reshape(P, K)
    pool = nets.node_pool
    pool_rows = _inverse(rows, pool)
    z_row = _listed(position, pool_rows, 0)
    zero_row = rows
    source_row = jnp.take_along_axis(pool, nets.conn_src, 1)
    source_row = jnp.where(source_row >= 0, source_row, zero_row)
    target_row = jnp.take_along_axis(pool, nets.conn_col, 1)
    w = jnp.where(nets.conn_inner, nets.conn_weight * jnp.take_along_axis(response, nets.conn_col, 1), 0.0)
    genome = jnp.arange(P, dtype=jnp.int32)[:, None]
    level_entries = _inverse(s.level_conns + CONN_BLOCK, nets.conn_level_entry)
    final_entries = _inverse(s.final + CONN_BLOCK, nets.conn_final_entry)
    node_start = _ends(nets.node_level, L, s.sources)
    tgt = _listed(target_row, level_entries, zero_row)
    return _Lists(
        w_in=w_in,
        w_out=w_in[:, :O].reshape(-1, w_in.shape[2]),
        out_act=nets.node_act[:, :O].reshape(-1),
        z_row=z_row,
        act=_listed(nets.node_act, pool_rows, 0),
        w_row=w_in.reshape(P * K, -1)[z_row],
        num_sources=jnp.sum((pool >= 0) & (pool < s.sources), dtype=jnp.int32),
        node_start=node_start,
        num_levels=jnp.max(nets.levels),
        src=_listed(source_row, level_entries, zero_row),
        tgt=tgt,
        w=_listed(w, level_entries, 0.0),
        # The list is sorted by target row, and the rows by level (padding last: the zero row), so each
        # level's connections start where the targets reach its first row.
        conn_start=jnp.searchsorted(tgt, node_start, side="left").astype(jnp.int32),
        final_src=_listed(source_row, final_entries, zero_row),
        final_tgt=_listed(genome * O + nets.conn_col, final_entries, P * O),
        final_w=_listed(w, final_entries, 0.0),
        num_final=jnp.sum(nets.conn_final_entry >= 0, dtype=jnp.int32),
    )


@functools.partial(jax.custom_vjp, nondiff_argnums=(0, 1))
def _bounded_loop(body: Callable, capacity: int, count, carry, operands):
    """``carry = body(index, carry, operands)`` for index in 0 .. count - 1, a traced ``count <= capacity``.

    A while loop: an unused step costs nothing, also under ``jax.vmap`` (where a skipping ``lax.cond`` turns
    into a select that computes every step). Reverse mode, not defined for while loops, differentiates the
    same steps as a scan over ``capacity`` that skips those past ``count`` (a custom VJP); forward mode
    (``jax.jvp``) is not defined. ``body`` must be a function of its arguments only (no traced closure)."""
    if capacity == 0:
        return carry
    step = lambda loop: (loop[0] + 1, body(loop[0], loop[1], operands))  # noqa: E731
    return jax.lax.while_loop(lambda loop: loop[0] < count, step, (jnp.zeros((), jnp.int32), carry))[1]


def _bounded_scan(body: Callable, capacity: int, count, carry, operands):
    """``_bounded_loop`` as a differentiable scan over ``capacity`` steps."""
    def step(carry, index):
        return jax.lax.cond(index < count, lambda c: body(index, c, operands), lambda c: c, carry), None

    return jax.lax.scan(step, carry, jnp.arange(capacity))[0]


def _bounded_loop_forward(body, capacity, count, carry, operands):
    return _bounded_loop(body, capacity, count, carry, operands), (count, carry, operands)


def _bounded_loop_backward(body, capacity, residuals, cotangent):
    count, carry, operands = residuals
    _, pullback = jax.vjp(lambda c, o: _bounded_scan(body, capacity, count, c, o), carry, operands)
    return (None, *pullback(cotangent))


_bounded_loop.defvjp(_bounded_loop_forward, _bounded_loop_backward)


def _blocks(count, block: int):
    return (count + block - 1) // block


def _write_nodes(activations, inputs_kind, index, pool, operands):
    """Block ``index`` of the nodes in pool rows ``first`` .. ``first + count - 1``: each row (holding the
    sum over the node's connections from non-input nodes, 0 for a source) plus the node's input-GEMM row,
    activated in place. Rows of the block past ``count`` are kept."""
    inputs, lists, first, count = operands
    row = first + index * NODE_BLOCK
    rows = lambda a: jax.lax.dynamic_slice_in_dim(a, row, NODE_BLOCK)
    z = rows(lists.w_row) @ inputs if inputs_kind == "shared" else inputs[rows(lists.z_row)]
    kept = rows(pool)
    block = jnp.where((index * NODE_BLOCK + jnp.arange(NODE_BLOCK) < count)[:, None],
                      _activate(kept + z, rows(lists.act), activations), kept)
    # The barrier keeps the block out of the update's fusion, so the pool is updated in place.
    return jax.lax.dynamic_update_slice_in_dim(pool, jax.lax.optimization_barrier(block), row, 0)


def _add_connections(index, values, operands):
    """Block ``index`` of the connections ``first`` .. ``first + count - 1`` of a list: weight x source value
    added to the target's row of ``values``; entries of the block past ``count`` are dropped."""
    pool, src, tgt, w, first, count = operands
    entry = first + index * CONN_BLOCK
    entries = lambda a: jax.lax.dynamic_slice_in_dim(a, entry, CONN_BLOCK)
    target = jnp.where(index * CONN_BLOCK + jnp.arange(CONN_BLOCK) < count, entries(tgt), values.shape[0])
    return values.at[target].add(entries(w)[:, None] * pool[entries(src)], mode="drop")


def _level(activations, inputs_kind, index, pool, operands):
    """Level ``index``: the connections into its nodes, then its nodes."""
    inputs, lists = operands
    first, end = lists.conn_start[index], lists.conn_start[index + 1]
    # The pool is both the values read and the rows written: the connections of a level come from earlier ones.
    pool = _bounded_loop(lambda i, values, ops: _add_connections(i, values, (values, *ops[1:])),
                         _blocks(lists.src.size, CONN_BLOCK), _blocks(end - first, CONN_BLOCK), pool,
                         (None, lists.src, lists.tgt, lists.w, first, end - first))
    first, end = lists.node_start[index], lists.node_start[index + 1]
    return _bounded_loop(functools.partial(_write_nodes, activations, inputs_kind), _blocks(lists.act.size, NODE_BLOCK),
                         _blocks(end - first, NODE_BLOCK), pool, (inputs, lists, first, end - first))


def _population_chunk(nets: Networks, lists: _Lists, x_t) -> jax.Array:
    """Outputs (P, O, S) of every genome for one chunk of samples: x_t (I+1, S) shared by every genome (one
    GEMM per block of nodes, computing only the needed rows), or x_t (P, I+1, S), one input set per genome
    (one batched GEMM over every position, then gathers)."""
    P, O = nets.size, nets.num_outputs
    s = nets.sizes
    if x_t.ndim == 2:
        inputs_kind, inputs, out = "shared", x_t, lists.w_out @ x_t
    else:
        z = jnp.einsum("pki,pis->pks", lists.w_in, x_t)
        inputs_kind, inputs, out = "rows", z.reshape(P * nets.node_mask.shape[1], -1), z[:, :O].reshape(P * O, -1)
    pool = jnp.zeros((lists.act.size + 1, out.shape[1]), out.dtype)  # the last row stays zero
    pool = _bounded_loop(functools.partial(_write_nodes, nets.activations, inputs_kind),
                         _blocks(s.sources, NODE_BLOCK), _blocks(lists.num_sources, NODE_BLOCK), pool,
                         (inputs, lists, jnp.zeros((), jnp.int32), lists.num_sources))
    pool = _bounded_loop(functools.partial(_level, nets.activations, inputs_kind), s.depth_capacity - 1,
                         lists.num_levels, pool, (inputs, lists))
    out = _bounded_loop(_add_connections, _blocks(lists.final_src.size, CONN_BLOCK),
                        _blocks(lists.num_final, CONN_BLOCK), out,
                        (pool, lists.final_src, lists.final_tgt, lists.final_w, jnp.zeros((), jnp.int32),
                         lists.num_final))
    return _activate(out, lists.out_act, nets.activations).reshape(P, O, -1)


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


def population_evaluator(nets: Networks, chunk_size: int | None = None) -> Callable:
    """``forward_population(nets, ., chunk_size)`` as a function of the inputs alone, with the population's
    evaluation arrays built once: inside a loop over time steps (an environment episode, a simulated reach)
    build it before the loop and call it every step (XLA does not hoist that work out of a while loop)."""
    lists = _population_lists(nets)

    def evaluate(x) -> jax.Array:
        x = jnp.asarray(x, jnp.float32)
        single = x.ndim == 1
        leading = (nets.size,) if x.ndim == 3 else ()
        x_t, _ = _chunks(x[None] if single else x, nets.num_inputs, chunk_size, leading)
        out = jax.lax.map(lambda chunk: _population_chunk(nets, lists, chunk), x_t)  # (n, P, O, chunk)
        n, P, O, chunk = out.shape
        out = out.transpose(1, 0, 3, 2).reshape(P, n * chunk, O)
        return out[:, 0] if single else out[:, :x.shape[-2]]

    return evaluate


@functools.partial(jax.jit, static_argnames=("chunk_size",))
def forward_population(nets: Networks, x, chunk_size: int | None = None) -> jax.Array:
    """Every genome on the same inputs: x (batch, I) -> (P, batch, O), x (I,) -> (P, O); or each genome on
    its own inputs: x (P, batch, I) -> (P, batch, O) (e.g. one simulated arm per genome).

    ``chunk_size`` evaluates the batch in chunks of that many samples (default: one chunk), which bounds
    the working memory; the result is the same. Called every step of a loop, ``population_evaluator``
    saves rebuilding the population's arrays each time.
    """
    return population_evaluator(nets, chunk_size)(x)


def _sweep(index, values, operands):
    """One Jacobi sweep over a genome's connections from non-input nodes: (K, S) values -> (K, S) (every sweep is
    the same, whatever its ``index``)."""
    net, z, w = operands
    total = jax.ops.segment_sum(w[:, None] * values[net.conn_src], net.conn_col, num_segments=z.shape[0])
    return _activate(z + total, net.node_act, net.activations)


@jax.jit
def forward(net: Networks, x) -> jax.Array:
    """One genome (``Networks`` without the leading axis): x (I,) -> (O,), x (batch, I) -> (batch, O).

    Evaluates every connection from a non-input node once per depth step (Jacobi sweeps over the genome's own
    slots: exact for a DAG of that depth; under ``jax.vmap`` as many sweeps as the deepest genome needs);
    meant for use under ``jax.vmap`` inside user code, and differentiable (reverse mode) with respect to
    the network's parameters and the inputs. For many genomes on many samples ``forward_population`` is
    faster.
    """
    nets = jax.tree.map(lambda a: a[None], net)
    x = jnp.asarray(x, jnp.float32)
    single = x.ndim == 1
    x_t, _ = _chunks(x[None] if single else x, net.num_inputs, None)
    response, bias = _node_terms(nets)
    z = _input_weights(nets, response, bias)[0] @ x_t[0]  # (K, S)
    w = jnp.where(net.conn_inner, net.conn_weight * response[0, net.conn_col], 0.0)
    # The depth-1 values are exact before the first sweep; a genome of depth d needs d - 1 sweeps.
    values = _bounded_loop(_sweep, net.sizes.depth_capacity - 1, net.depth - 1,
                           _activate(z, net.node_act, net.activations), (net, z, w))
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
    lists = _population_lists(nets)
    per_sample = jax.vmap(loss_fn, in_axes=(1, 0))  # one genome: (O, chunk) outputs, (chunk, ...) targets
    losses_of = jax.vmap(per_sample, in_axes=(0, 0 if per_genome else None))

    def body(total, chunk_inputs):
        x_chunk, y_chunk, real = chunk_inputs
        losses = losses_of(_population_chunk(nets, lists, x_chunk), y_chunk)
        if losses.shape != (nets.size, chunk):
            raise ValueError(f"loss_fn must return a scalar per sample; got shape {losses.shape[2:]}")
        return total + jnp.sum(jnp.where(real, losses, 0.0), axis=1), None

    total, _ = jax.lax.scan(body, jnp.zeros(nets.size, jnp.float32), (x_t, y_chunks, mask))
    return total

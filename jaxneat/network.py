"""Device side of network evaluation: jitted forward passes over ``Networks`` (built by
``jaxneat.network_build.compile_networks``; node semantics are described there).

``forward_population`` works per chunk of samples, with the samples on the minor axis so that every gather
moves a contiguous row of samples:

1. The input GEMM: every connection fed by an input or the bias node, plus the node biases, is a row of
   ``W_in (P*K, I+1)`` (K = node capacity minus the inputs) times ``[x; 1] (I+1, S)``. In NEAT networks most
   connections come from the inputs, so this is most of the work; only the rows that are needed are
   multiplied: the outputs, the sources and, inside their level's step, the level nodes.
2. Only nodes that feed another node need a value inside the network: the depth-1 ones ("sources") are
   activated straight from their GEMM row, the deeper ones ("level nodes") one step per level, each step
   gathering the values of their non-input sources. The steps run in a while loop over the traced number of
   levels in use, so a deeper population changes no shape; reverse mode differentiates the same steps as a
   ``lax.scan`` over the depth capacity that skips the unused ones (a custom VJP).
3. Every output is ``activation(its GEMM row + its connections from non-input nodes)`` in one final step.

The population-wide lists (sources, each level's nodes and connections, the connections into outputs) are
scattered from the per-genome index arrays of ``Networks`` inside the traced function, with the static sizes
of ``Networks.sizes``; padding follows the population's totals rather than its widest genome.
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


class _Levels(NamedTuple):
    """Per level (leading axis: depth capacity - 1): its nodes and the connections into them."""

    z_row: jax.Array  # (L, width) flat position (genome * K + position) of the node, 0 for padding
    act: jax.Array  # (L, width) activation index
    w_in: jax.Array  # (L, width, I+1) the nodes' input-GEMM rows
    src: jax.Array  # (L, conn width) pool row of the connection's source (the zero row for padding)
    tgt: jax.Array  # (L, conn width) entry of the target in its level, ascending (last entry for padding)
    w: jax.Array  # (L, conn width) response-scaled weight, 0 for padding


class _Dense(NamedTuple):
    """Evaluation arrays of ``forward_population``, built inside the traced function."""

    w_in: jax.Array  # (P, K, I+1): every position (for per-genome inputs)
    w_out: jax.Array  # (P*O, I+1)
    w_source: jax.Array  # (sources, I+1)
    source_z_row: jax.Array  # (sources,) genome * K + position
    source_act: jax.Array
    levels: _Levels
    num_levels: jax.Array  # () levels in use
    final_src: jax.Array
    final_tgt: jax.Array
    final_w: jax.Array
    out_act: jax.Array  # (P*O,)


def _scatter(size: int, entries, values, fill):
    """A list of ``size`` entries holding ``values`` at ``entries`` (flat; entries outside are dropped)."""
    entries, values = entries.reshape(-1), values.reshape(-1)
    entries = jnp.where(entries >= 0, entries, size)
    return jnp.full(size, fill, values.dtype).at[entries].set(values, mode="drop")


def _population_dense(nets: Networks) -> _Dense:
    P, K = nets.node_mask.shape
    O = nets.num_outputs
    s = nets.sizes
    L, W, V = s.depth_capacity - 1, s.level_width, s.level_conn_width
    response, bias = _node_terms(nets)
    w_in = _input_weights(nets, response, bias)
    rows = w_in.reshape(P * K, -1)

    position = jnp.arange(P * K, dtype=jnp.int32).reshape(P, K)
    pool = nets.node_pool
    is_source = (pool >= 0) & (pool < s.sources)
    source_z_row = _scatter(s.sources, jnp.where(is_source, pool, -1), position, 0)
    source_act = _scatter(s.sources, jnp.where(is_source, pool, -1), nets.node_act, 0)
    level_entry = jnp.where(pool >= s.sources, pool - s.sources, -1)
    level_z_row = _scatter(L * W, level_entry, position, 0).reshape(L, W)
    level_act = _scatter(L * W, level_entry, nets.node_act, 0).reshape(L, W)

    zero_row = s.sources + L * W
    source_row = jnp.take_along_axis(pool, nets.conn_src, 1)
    source_row = jnp.where(source_row >= 0, source_row, zero_row)
    target_row = jnp.take_along_axis(pool, nets.conn_col, 1)
    w = jnp.where(nets.conn_inner, nets.conn_weight * jnp.take_along_axis(response, nets.conn_col, 1), 0.0)
    entry = nets.conn_level_entry
    final = nets.conn_final_entry
    genome = jnp.arange(P, dtype=jnp.int32)[:, None]
    return _Dense(
        w_in=w_in,
        w_out=w_in[:, :O].reshape(-1, w_in.shape[2]),
        w_source=rows[source_z_row],
        source_z_row=source_z_row,
        source_act=source_act,
        levels=_Levels(
            z_row=level_z_row,
            act=level_act,
            w_in=rows[level_z_row],
            src=_scatter(L * V, entry, source_row, zero_row).reshape(L, V),
            tgt=_scatter(L * V, entry, (target_row - s.sources) % W, W - 1).reshape(L, V),
            w=_scatter(L * V, entry, w, 0.0).reshape(L, V),
        ),
        num_levels=jnp.max(nets.levels),
        final_src=_scatter(s.final, final, source_row, zero_row),
        final_tgt=_scatter(s.final, final, genome * O + nets.conn_col, P * O - 1),
        final_w=_scatter(s.final, final, w, 0.0),
        out_act=nets.node_act[:, :O].reshape(-1),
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


def _level_step(activations, width, sources, inputs_kind, index, pool, operands):
    """Level ``index`` of the pool: its nodes' input-GEMM rows (from the shared inputs ``x_t`` or from the
    per-genome GEMM ``rows``) plus their connections from the pool, activated and written in place."""
    inputs, levels = operands
    step = jax.tree.map(lambda a: a[index], levels)
    level_z = step.w_in @ inputs if inputs_kind == "shared" else inputs[step.z_row]
    pre = level_z + jax.ops.segment_sum(step.w[:, None] * pool[step.src], step.tgt, num_segments=width,
                                        indices_are_sorted=True)
    # The barrier keeps the block out of the update's fusion, so the pool is updated in place.
    block = jax.lax.optimization_barrier(_activate(pre, step.act, activations))
    return jax.lax.dynamic_update_slice(pool, block, (sources + width * index, 0))


def _population_chunk(nets: Networks, dense: _Dense, x_t) -> jax.Array:
    """Outputs (P, O, S) of every genome for one chunk of samples: x_t (I+1, S) shared by every genome (one
    GEMM per kind of row, computing only the needed rows: slicing one large GEMM result is much slower on
    the CPU backend), or x_t (P, I+1, S), one input set per genome (one batched GEMM over every position,
    then gathers)."""
    P, O = nets.size, nets.num_outputs
    s = nets.sizes
    W = s.level_width
    lv = dense.levels
    if x_t.ndim == 2:
        out, z_source = dense.w_out @ x_t, dense.w_source @ x_t
    else:
        z = jnp.einsum("pki,pis->pks", dense.w_in, x_t)
        rows = z.reshape(P * nets.node_mask.shape[1], -1)
        out, z_source = z[:, :O].reshape(-1, z.shape[2]), rows[dense.source_z_row]
    S = out.shape[1]
    pool = jnp.concatenate([_activate(z_source, dense.source_act, nets.activations),
                            jnp.zeros(((s.depth_capacity - 1) * W + 1, S), out.dtype)])
    level = functools.partial(_level_step, nets.activations, W, s.sources, "rows" if x_t.ndim == 3 else "shared")
    pool = _bounded_loop(level, s.depth_capacity - 1, dense.num_levels, pool, (rows if x_t.ndim == 3 else x_t, lv))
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


def population_evaluator(nets: Networks, chunk_size: int | None = None) -> Callable:
    """``forward_population(nets, ., chunk_size)`` as a function of the inputs alone, with the population's
    evaluation arrays built once: inside a loop over time steps (an environment episode, a simulated reach)
    build it before the loop and call it every step (XLA does not hoist that work out of a while loop)."""
    dense = _population_dense(nets)

    def evaluate(x) -> jax.Array:
        x = jnp.asarray(x, jnp.float32)
        single = x.ndim == 1
        leading = (nets.size,) if x.ndim == 3 else ()
        x_t, _ = _chunks(x[None] if single else x, nets.num_inputs, chunk_size, leading)
        out = jax.lax.map(lambda chunk: _population_chunk(nets, dense, chunk), x_t)  # (n, P, O, chunk)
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

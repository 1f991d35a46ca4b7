"""Recurrent networks with memory: NEAT genomes evaluated step by step, their node values carried over.

Semantics (those of neat-python's ``RecurrentNetwork``): at every step the input nodes take this step's
inputs and the bias node is 1, and every hidden and output node is computed from the *previous* step's node
values, ``value = activation(bias + response * sum(weight * previous value_in))`` over its enabled incoming
connections, whether they run forward, backward or loop onto the node itself. The values persist between
steps, so a network can remember (velocity estimates from positions, integrals of an error); a signal needs
one step per connection to travel from the inputs to the outputs. The state starts at zero. One deliberate
difference from neat-python: a node with no enabled incoming connection gives ``activation(bias)``, as in
this package's feed-forward networks (neat-python leaves it at 0).

Host side, :func:`compile_recurrent` turns a population into :class:`RecurrentNetworks`: per connection slot
its source and target node slot and whether it is enabled, per node slot its activation; every shape depends
only on the population size and the capacities, so a user's jitted function compiles once per run. The
trainable parameters stay in the genome's slot order, as in :class:`jaxneat.Networks`.

Device side, one step is a dense (N, N) weight matrix per genome (built inside the traced function from the
slot arrays) applied to the node values: for the capacities NEAT reaches (tens of nodes) a batched matrix
product beats a scatter over connections. ``recurrent_step`` works for the whole population (under ``jit``,
``vmap`` and inside ``lax.scan``); ``recurrent_step_one`` is the one-genome form for ``jax.vmap``.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from jaxneat.activations import apply_activation
from jaxneat.genome import NODE_HIDDEN, NODE_OUTPUT, Population
from jaxneat.graph import node_slots
from jaxneat.network_build import fixed_layout, resolve_activations

__all__ = ["RecurrentNetworks", "compile_recurrent", "recurrent_state", "recurrent_step", "recurrent_step_one"]


@functools.partial(
    jax.tree_util.register_dataclass,
    data_fields=["conn_weight", "node_bias", "node_response", "conn_src", "conn_dst", "conn_active",
                 "node_act", "node_computed"],
    meta_fields=["num_inputs", "has_bias", "num_outputs", "activations"],
)
@dataclasses.dataclass(frozen=True)
class RecurrentNetworks:
    """Recurrent networks of P genomes, every array with the leading genome axis (drop it for one genome).

    Node slot order is the genome's: inputs, the bias node (if any), outputs, hidden nodes.
    """

    conn_weight: jax.Array  # (P, C) float32, the genome's connection weights
    node_bias: jax.Array  # (P, N) float32
    node_response: jax.Array  # (P, N) float32
    conn_src: jax.Array  # (P, C) int32, node slot of the connection's in node (0 where inactive)
    conn_dst: jax.Array  # (P, C) int32, node slot of its out node (0 where inactive)
    conn_active: jax.Array  # (P, C) bool, valid and enabled
    node_act: jax.Array  # (P, N) int32, activation table index of the node
    node_computed: jax.Array  # (P, N) bool, a valid hidden or output node
    num_inputs: int
    has_bias: bool
    num_outputs: int
    activations: tuple[int, ...]  # the activation table indices the compiled code handles

    @property
    def size(self) -> int:
        return self.conn_weight.shape[0]

    @property
    def num_fixed_inputs(self) -> int:
        return self.num_inputs + int(self.has_bias)


def compile_recurrent(population: Population, activations: Sequence[int | str] | None = None
                      ) -> RecurrentNetworks:
    """The device arrays of every genome of ``population`` for step-by-step evaluation (cycles allowed).

    ``activations``: the activation functions (indices or names) the compiled code handles; default the whole
    table. Pass the run's fixed set (as ``NEAT.networks`` does) for speed and keep it the same across
    generations. A node using an activation outside the set is a ``ValueError`` naming the genome.
    """
    kind, valid = population.node_kind, population.node_valid
    n_in, n_bias, n_out = fixed_layout(population)
    has_bias = bool(n_bias)
    computed = valid & ((kind == NODE_HIDDEN) | (kind == NODE_OUTPUT))
    chosen = resolve_activations(population, computed, activations)
    active = population.conn_valid & population.conn_enabled
    src, src_found = node_slots(population.node_id, valid, population.conn_in)
    dst, dst_found = node_slots(population.node_id, valid, population.conn_out)
    missing = active & ~(src_found & dst_found)
    if missing.any():
        p, c = np.argwhere(missing)[0]
        raise ValueError(f"genome {p}: connection slot {c} refers to a node the genome does not have")
    into_fixed_input = active & (dst < n_in + int(has_bias))
    if into_fixed_input.any():
        p, c = np.argwhere(into_fixed_input)[0]
        raise ValueError(f"genome {p}: enabled connection slot {c} ends in an input or bias node")
    arrays = dict(
        conn_weight=population.conn_weight.astype(np.float32),
        node_bias=population.node_bias.astype(np.float32),
        node_response=population.node_response.astype(np.float32),
        conn_src=np.where(active, src, 0).astype(np.int32),
        conn_dst=np.where(active, dst, 0).astype(np.int32),
        conn_active=active,
        node_act=population.node_activation.astype(np.int32),
        node_computed=computed,
    )
    return RecurrentNetworks(**jax.device_put(arrays), num_inputs=n_in, has_bias=has_bias, num_outputs=n_out,
                             activations=chosen)


def recurrent_state(nets: RecurrentNetworks, batch_shape: tuple[int, ...] = ()) -> jax.Array:
    """Zero node values, one set per genome and batch element: (P, *batch_shape, N) float32."""
    return jnp.zeros((nets.size, *batch_shape, nets.node_bias.shape[-1]), jnp.float32)


def recurrent_step_one(net: RecurrentNetworks, state, x) -> tuple[jax.Array, jax.Array]:
    """One step of one genome (``RecurrentNetworks`` without the genome axis): state (*batch, N) and
    x (*batch, I) -> (new state (*batch, N), outputs (*batch, O))."""
    state = jnp.asarray(state, jnp.float32)
    x = jnp.broadcast_to(jnp.asarray(x, jnp.float32), state.shape[:-1] + (net.num_inputs,))
    values = state.at[..., :net.num_inputs].set(x)
    if net.has_bias:
        values = values.at[..., net.num_inputs].set(1.0)
    n = state.shape[-1]
    # weight[target, source]; segment sums by the (target, source) pair, so duplicate slots would add up.
    weight = jnp.zeros((n, n), jnp.float32).at[net.conn_dst, net.conn_src].add(
        jnp.where(net.conn_active, net.conn_weight, 0.0))
    z = net.node_bias + net.node_response * (values @ weight.T)
    new = jnp.where(net.node_computed, apply_activation(net.node_act, z, net.activations), values)
    first = net.num_fixed_inputs
    return new, new[..., first:first + net.num_outputs]


def recurrent_step(nets: RecurrentNetworks, state, x) -> tuple[jax.Array, jax.Array]:
    """One step of every genome: state (P, *batch, N) from :func:`recurrent_state`; x (*batch, I), the same
    inputs for every genome, or (P, *batch, I), each genome its own. Returns (state, outputs (P, *batch, O))."""
    x = jnp.asarray(x, jnp.float32)
    state = jnp.asarray(state)
    if x.ndim not in (state.ndim - 1, state.ndim) or x.shape[-1] != nets.num_inputs:
        raise ValueError(f"x has shape {x.shape}; with a state of shape {state.shape} expected "
                         f"{state.shape[1:-1] + (nets.num_inputs,)} or {state.shape[:-1] + (nets.num_inputs,)}")
    return jax.vmap(recurrent_step_one, in_axes=(0, 0, 0 if x.ndim == state.ndim else None))(nets, state, x)

"""Gradient refinement of evolved networks inside the NEAT loop (Lamarckian or Baldwinian learning).

NEAT evolves topology and weights together; since a population's evaluation here is a differentiable JAX
function of the genomes' parameter arrays (``jaxneat.network``), the weights of promising genomes can also
be tuned by a few gradient steps, a memetic / hybrid scheme in the spirit of Hinton & Nowlan (1987), "How
learning can guide evolution" (Baldwin effect) and of Lamarckian evolution of network weights.

Config keys (``jaxneat.config.NEATConfig``; off while ``refine_every = 0``): at every generation g with
``g % refine_every == 0``, after the population is evaluated and before ``NEAT.tell``, the ``refine_top``
best genomes of every species take ``refine_steps`` Adam steps (optax, ``refine_learning_rate``; each
gradient first clipped to the global norm ``refine_clip_norm`` if it is > 0) on the refinement loss, a (P,)
per-genome loss of the compiled networks. Only the connection weights of valid,
enabled connections and (with ``refine_biases``) the biases of hidden and output nodes move: the gradient
of every other slot (disabled genes, empty padding slots, inputs) is masked to zero and the slot is kept
as it was, so the topology never changes. Refined values are clipped to the config's weight and bias
ranges. A genome whose refined fitness is not better than its evaluated one (or not finite) keeps its
parameters and fitness ("rejected").

- ``refine_mode = "lamarckian"``: the refined parameters are written into the population
  (``jaxneat.state.replace_parameters``), so offspring inherit them, and the refined fitness is told.
- ``refine_mode = "baldwinian"``: the genomes stay as evolved; only their fitness is the refined one
  (fitness of what the genome can learn). ``state.best_genome`` is then an unrefined genome carrying its
  refined fitness: ``refine_genome`` gives the network that fitness belongs to.

Use ``NEAT.run(fitness_fn, generations, refinement=Refinement(loss_fn, data))``, or in a custom loop
``state, fitness, info = refine(neat, state, fitness, refinement, fitness_fn)`` followed by
``neat.tell(state, fitness, refine_info=info)`` (``tell`` refuses a generation that is due for refinement
without one, so a config asking for refinement is never silently ignored).
The refined genomes are compiled as a sub-population padded to a power of two (at least 8) by repeating
the first; the loss evaluates each genome with ``jaxneat.network.forward`` (``forward_all``), so the
compiled Adam loop depends only on the batch size, the capacities and the depth capacity, and compiles a
few times per run rather than per call. The refined fitness is scored on the generation's own compiled
population with the refined parameters swapped in (no new compilation).

``refine_genome`` refines one genome outside the loop (e.g. an evolved controller on a costly loss such as
a closed loop through a simulator, where ``min_batch = 1`` avoids computing the padding copies); a genome
of a recurrent config is compiled as ``jaxneat.recurrent.RecurrentNetworks`` for a loss that steps it.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxneat.arrays import rank_in_groups
from jaxneat.genome import NODE_HIDDEN, NODE_OUTPUT, Genome, Population, capacity_for, next_pow2
from jaxneat.network import Networks, compile_networks, forward, with_parameters
from jaxneat.recurrent import compile_recurrent
from jaxneat.state import replace_parameters

MIN_BATCH = 8


@dataclasses.dataclass(frozen=True)
class Refinement:
    """What refinement trains on: ``loss_fn(nets, data) -> (P,)`` per-genome loss, differentiable in
    ``nets.conn_weight`` / ``nets.node_bias`` (a module-level function: it is static in the jitted loop),
    and ``data``, a pytree of arrays (traced). Evaluate ``nets`` with ``forward_all``. ``weighted_mse``
    with ``(x, y, w)`` is the regression loss."""

    loss_fn: Callable
    data: Any


def forward_all(nets: Networks, x) -> jax.Array:
    """Every genome of ``nets`` on x (S, I): (P, S, O), through ``jaxneat.network.forward``."""
    return jax.vmap(forward, in_axes=(0, None))(nets, x)


def weighted_mse(nets, data):
    """Per-genome weighted mean squared error (P,): data = (x (S, I), y (S, O), w (S,)),
    sum_s w_s ||net(x_s) - y_s||^2 / (O sum_s w_s)."""
    x, y, w = data
    error = jnp.sum(jnp.square(forward_all(nets, x) - y), axis=-1)
    return error @ w / (jnp.sum(w) * y.shape[-1])


def regression_refinement(x, y, weights=None) -> Refinement:
    """The ``weighted_mse`` refinement on inputs x (S, I), targets y (S, O), sample weights (S,) (default 1)."""
    x, y = jnp.asarray(x, jnp.float32), jnp.asarray(y, jnp.float32)
    if x.ndim != 2 or y.ndim != 2 or x.shape[0] != y.shape[0]:
        raise ValueError(f"x and y must be (S, I) and (S, O) with the same S, got {x.shape} and {y.shape}")
    w = jnp.ones(x.shape[0], jnp.float32) if weights is None else jnp.asarray(weights, jnp.float32)
    if w.shape != (x.shape[0],):
        raise ValueError(f"weights must have shape ({x.shape[0]},), got {w.shape}")
    return Refinement(weighted_mse, (x, y, w))


def select(member_species: np.ndarray, fitness: np.ndarray, top: int) -> np.ndarray:
    """Indices of the ``top`` best genomes (by fitness, NaN last) of every species, ascending."""
    score = np.where(np.isfinite(fitness), fitness, -np.inf)
    return np.flatnonzero(rank_in_groups(member_species, key=-score) < top)  # rank 0: the species' best


def gradient_masks(population: Population, biases: bool) -> tuple[np.ndarray, np.ndarray]:
    """(conn (P, C), node (P, N)) bool: the slots refinement may change (valid enabled connections; valid
    hidden and output nodes if ``biases``)."""
    conn = population.conn_valid & population.conn_enabled
    node = population.node_valid & np.isin(population.node_kind, (NODE_HIDDEN, NODE_OUTPUT)) & biases
    return conn, node


@functools.partial(jax.jit, static_argnames=("loss_fn", "steps", "clip_norm"))
def _adam(nets, conn_mask, node_mask, data, loss_fn, steps, learning_rate, weight_range, bias_range, clip_norm):
    """``steps`` masked Adam steps on sum_p loss_p, each gradient first clipped to the global norm
    ``clip_norm`` (0: not clipped): (conn_weight, node_bias, loss before (P,), after (P,))."""
    optimizer = optax.adam(learning_rate)
    if clip_norm:
        optimizer = optax.chain(optax.clip_by_global_norm(clip_norm), optimizer)
    params = (nets.conn_weight, nets.node_bias)
    masks = (conn_mask, node_mask)
    ranges = (weight_range, bias_range)

    def total(params):  # the summed loss to differentiate, and every genome's
        per_genome = loss_fn(with_parameters(nets, *params), data)
        return jnp.sum(per_genome), per_genome

    # The loss before each update is the value of its gradient's evaluation; one more evaluation, whose
    # update is not applied, gives the loss after the last step. So the compiled program holds the loss once
    # (inside its gradient), not twice more for the losses before and after.
    def step(carry, index):
        params, opt_state = carry
        (_, loss), grads = jax.value_and_grad(total, has_aux=True)(params)
        grads = jax.tree.map(lambda g, m: jnp.where(m, g, 0.0), grads, masks)
        updates, opt_state = optimizer.update(grads, opt_state, params)
        apply = index < steps  # the extra evaluation's update is not applied (its optimizer state is dropped)
        params = jax.tree.map(lambda q, u, m, r: jnp.where(m & apply, jnp.clip(q + u, r[0], r[1]), q),
                              params, updates, masks, ranges)
        return (params, opt_state), loss

    (params, _), loss = jax.lax.scan(step, (params, optimizer.init(params)), jnp.arange(steps + 1))
    return params[0], params[1], loss[0], loss[-1]


def _compiled(population: Population, config, activations, depth_capacity):
    """``population``'s networks as the config evaluates them: ``Networks``, or ``RecurrentNetworks`` for a
    recurrent config (feed_forward = false)."""
    if config.feed_forward:
        return compile_networks(population, activations=activations, depth_capacity=depth_capacity)
    return compile_recurrent(population, activations=activations)


def refine_population(population: Population, config, activations, refinement: Refinement,
                      min_batch: int = MIN_BATCH):
    """Refine every genome of ``population`` (``config``'s refine_* keys, ``activations`` as the run's
    ``NEAT.activations``). Returns a dict of host arrays over its P genomes: conn_weight (P, C), node_bias
    (P, N), loss_before, loss_after (P,). Nothing is accepted or rejected here (``refine`` does that).

    The genomes are compiled as a batch of at least ``min_batch`` (a power of two), so that batches of
    similar sizes share one compiled loop; a recurrent config (feed_forward = false) compiles them as
    ``jaxneat.recurrent.RecurrentNetworks``, for a loss that steps them itself."""
    n = population.size
    padded = max(min_batch, next_pow2(n))
    batch = population.take(np.r_[np.arange(n), np.zeros(padded - n, np.int64)])
    nets = _compiled(batch, config, activations, config.depth_capacity or None)
    conn_mask, node_mask = gradient_masks(batch, config.refine_biases)
    weight, bias, before, after = _adam(
        nets, jnp.asarray(conn_mask), jnp.asarray(node_mask), refinement.data, refinement.loss_fn,
        int(config.refine_steps), jnp.float32(config.refine_learning_rate),
        jnp.array([config.weight_min_value, config.weight_max_value], jnp.float32),
        jnp.array([config.bias_min_value, config.bias_max_value], jnp.float32), float(config.refine_clip_norm))
    return {"conn_weight": np.asarray(weight)[:n], "node_bias": np.asarray(bias)[:n],
            "loss_before": np.asarray(before, np.float64)[:n], "loss_after": np.asarray(after, np.float64)[:n]}


def refine(neat, state, fitness, refinement: Refinement, fitness_fn: Callable, nets: Networks | None = None):
    """Refine the ``refine_top`` best genomes of every species of ``state`` (evaluated as ``fitness``).

    Returns ``(state, fitness, info)``: in Lamarckian mode the state's population carries the accepted
    refined parameters; the fitness (a copy) holds the refined fitness of every accepted genome; ``info``
    (for ``NEAT.tell(..., refine_info=info)``) counts refined / accepted genomes and times the refinement.
    ``fitness_fn(nets) -> (P,)`` is the evolution's fitness: it scores ``nets`` (the population's compiled
    networks, as just evaluated; compiled here if None) with the refined parameters swapped in.
    """
    start = time.perf_counter()
    c = neat.config
    fitness = np.array(fitness, np.float64)
    chosen = select(state.member_species, fitness, c.refine_top)
    result = refine_population(state.population.take(chosen), c, neat.activations, refinement)
    nets = neat.networks(state) if nets is None else nets
    weight, bias = np.array(nets.conn_weight), np.array(nets.node_bias)
    weight[chosen], bias[chosen] = result["conn_weight"], result["node_bias"]
    result["fitness"] = np.asarray(fitness_fn(with_parameters(nets, weight, bias)), np.float64)[chosen]
    finite = (np.isfinite(result["fitness"]) & np.all(np.isfinite(result["conn_weight"]), axis=1)
              & np.all(np.isfinite(result["node_bias"]), axis=1))
    accepted = finite & ~(result["fitness"] <= np.where(np.isfinite(fitness[chosen]), fitness[chosen], -np.inf))
    gain = np.where(accepted, result["fitness"] - np.where(np.isfinite(fitness[chosen]), fitness[chosen], 0.0), 0.0)
    if c.refine_mode == "lamarckian" and accepted.any():
        state = replace_parameters(state, chosen[accepted], conn_weight=result["conn_weight"][accepted],
                                   node_bias=result["node_bias"][accepted])
    fitness[chosen[accepted]] = result["fitness"][accepted]
    info = {
        "refined": int(chosen.size),
        "refine_accepted": int(accepted.sum()),
        "refine_nonfinite": int((~finite).sum()),
        "refine_mean_gain": float(gain[accepted].mean()) if accepted.any() else 0.0,
        "refine_seconds": time.perf_counter() - start,
    }
    return state, fitness, info


def refine_genome(neat, genome: Genome, refinement: Refinement, fitness_fn: Callable | None = None,
                  node_capacity: int | None = None, conn_capacity: int | None = None,
                  min_batch: int = MIN_BATCH) -> Genome:
    """``genome`` after one refinement (its config's refine_* keys), with the refined fitness if
    ``fitness_fn`` is given: e.g. the network a Baldwinian run's champion's fitness belongs to. The
    capacities (``jaxneat.genome.capacity_for``: these when the genome fits, default the genome's own counts
    rounded up to powers of two) and ``min_batch`` only decide the compiled shapes: pass the run's capacities
    to reuse one compiled refinement for every genome of the run and every seed of its config, or
    ``min_batch = 1`` where the loss is costly and nothing is to be reused (the copies that pad the batch cost
    as much as the genome)."""
    population = Population.from_genomes([genome], capacity_for(genome.num_nodes, node_capacity),
                                         capacity_for(genome.num_connections, conn_capacity))
    result = refine_population(population, neat.config, neat.activations, refinement, min_batch)
    conn, node = gradient_masks(population, neat.config.refine_biases)
    population.conn_weight[:] = np.where(conn, result["conn_weight"], population.conn_weight)
    population.node_bias[:] = np.where(node, result["node_bias"], population.node_bias)
    if fitness_fn is None:
        return population.genome(0, fitness=genome.fitness)
    fitness = fitness_fn(_compiled(population, neat.config, neat.activations, neat.depth_capacity))
    return population.genome(0, fitness=float(np.asarray(fitness)[0]))

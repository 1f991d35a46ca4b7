"""NEAT's double pole benchmarks: whole-population episodes of the double pole cart in one jitted call.

``run_episodes`` balances P controllers x B start states at once: a ``lax.while_loop`` over decisions that
stops as soon as every episode has failed (or ``max_steps`` is reached), a few decisions per loop iteration,
failed episodes masked (frozen) until the rest are done. The controller is a pair of functions
(``Controller``) so that the same loop drives feed-forward networks (no memory) and, once they exist,
recurrent networks with state:

    init(nets, batch_shape) -> carry                    # batch_shape = (P, B)
    step(nets, carry, inputs (P, B, I)) -> (carry, outputs (P, B, O))

Its first output ``o`` in (0, 1) (a sigmoid unit) becomes the action ``2 o - 1`` in [-1, 1], i.e. a force of
``(o - 0.5) * 20`` N as in the NEAT reference code (``action_mode="continuous"``), or the sign of ``o - 0.5``
times the full 10 N (``"bang_bang"``).

Fitness functions:
- with velocities (Markovian): the number of decisions balanced, up to 100,000 (NEAT paper, section 5);
- without velocities: the damping fitness of Gruau, Whitley & Pyeatt (1996) as used by the NEAT paper, over
  an episode of at most 1,000 decisions: ``f = 0.1 f1 + 0.9 f2`` with ``f1 = t / 1000`` (t = decisions
  balanced) and ``f2 = 0.75 / sum over the last 100 balanced decisions of (|x| + |x_dot| + |theta1| +
  |theta1_dot|)`` (SI units, the state after each decision) when ``t >= 100``, else ``f2 = 0``;
- generalisation (Gruau et al. 1996): from each of the 625 start states of
  ``double_pole.generalization_start_states``, does the controller balance 1,000 decisions? The score is
  how many it does; a solution of the non-Markovian task needs 100,000 decisions from the standard start and
  a score of at least 200.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from experiments.envs import double_pole
from jaxneat import forward, population_evaluator

__all__ = [
    "ACTION_MODES", "Controller", "DAMPING_WINDOW", "Episodes", "FEED_FORWARD", "FEED_FORWARD_EACH",
    "GENERALIZATION_STEPS", "GRUAU_STEPS", "damping_fitness", "generalization_scores", "run_episodes",
    "standard_starts",
]

GRUAU_STEPS = 1_000  # decisions of one damping-fitness episode (Gruau et al. 1996; NEAT reference code)
DAMPING_WINDOW = 100  # decisions summed by f2
GENERALIZATION_STEPS = 1_000  # decisions to balance from each generalisation start state
ACTION_MODES = ("continuous", "bang_bang")


def _as_is(nets):
    return nets


class Controller(NamedTuple):
    """A population's controller: ``init(nets, batch_shape) -> carry``, ``step(prepared, carry, x) -> (carry,
    y)`` with x (P, B, I) and y (P, B, O), where ``prepared = prepare(nets)`` is computed once per episode
    batch, before the loop (default: ``nets`` as they are). Module-level functions, so that the controller is
    a static jit argument."""

    init: Callable[[Any, tuple[int, ...]], Any]
    step: Callable[[Any, Any, jax.Array], tuple[Any, jax.Array]]
    prepare: Callable[[Any], Any] = _as_is


def _no_memory(nets, batch_shape):
    del nets, batch_shape
    return ()


def _population_step(evaluate, carry, x):
    return carry, evaluate(x)


def _each_genome_step(nets, carry, x):
    return carry, jax.vmap(forward)(nets, x)


# Feed-forward networks (no memory): ``forward_population`` on the compiled population as is (its arrays
# built once, by ``population_evaluator``), or ``vmap(forward)``, which also takes any slice of it
# (``jax.tree.map(lambda a: a[index], nets)``).
FEED_FORWARD = Controller(_no_memory, _population_step, population_evaluator)
FEED_FORWARD_EACH = Controller(_no_memory, _each_genome_step)


class Episodes(NamedTuple):
    steps: jax.Array  # (P, B) int32: decisions balanced (the failing decision not counted)
    damping: jax.Array  # (P, B): sum of damping_term over the last DAMPING_WINDOW balanced decisions
    decisions: jax.Array  # () int32: decisions simulated before the loop stopped (early out)


def standard_starts(params: double_pole.DoublePoleParams, population: int) -> jax.Array:
    """(population, 1, 6): every genome from the standard start state."""
    q = double_pole.initial_state(params).q
    return jnp.broadcast_to(q, (population, 1, 6))


def _actions(outputs, action_mode: str):
    o = outputs[..., 0]
    if action_mode == "bang_bang":
        return jnp.where(o > 0.5, 1.0, -1.0).astype(o.dtype)
    return 2.0 * o - 1.0


@functools.partial(jax.jit, static_argnames=("controller", "velocities", "track_damping", "action_mode",
                                             "unroll"))
def run_episodes(params: double_pole.DoublePoleParams, controller: Controller, nets, starts, *,
                 max_steps: int, velocities: bool, track_damping: bool = False,
                 action_mode: str = "continuous", unroll: int = 1) -> Episodes:
    """Balance from ``starts`` (P, B, 6) for at most ``max_steps`` decisions, every episode at once.

    The loop runs ``unroll`` decisions per iteration (fewer iterations; an episode past its end is masked)
    and stops at the first iteration boundary where no episode is still balancing. ``max_steps`` is data, so
    one compilation serves every episode length.
    """
    if action_mode not in ACTION_MODES:
        raise ValueError(f"run_episodes: action_mode must be one of {ACTION_MODES}, got {action_mode!r}")
    starts = jnp.asarray(starts)
    if starts.ndim != 3 or starts.shape[-1] != 6:
        raise ValueError(f"run_episodes: starts must have shape (P, B, 6), got {starts.shape}")
    batch = starts.shape[:2]
    max_steps = jnp.asarray(max_steps, jnp.int32)
    window = jnp.zeros((*batch, DAMPING_WINDOW if track_damping else 0), starts.dtype)

    prepared = controller.prepare(nets)  # outside the loop: XLA does not hoist it

    def decide(carry):  # the state as a tuple of 6 (P, B) arrays, elementwise physics
        t, q, alive, steps, memory, window = carry
        memory, outputs = controller.step(prepared, memory, double_pole.network_inputs(q, velocities))
        active = alive & (t < max_steps)
        q_next = double_pole.decision_components(params, q, _actions(outputs, action_mode).astype(starts.dtype))
        balanced = active & ~double_pole.out_of_bounds(params, q_next)
        if track_damping:  # every active episode has balanced exactly t decisions so far
            slot = t % DAMPING_WINDOW
            window = window.at[..., slot].set(jnp.where(balanced, double_pole.damping_term(q_next),
                                                        window[..., slot]))
        q = tuple(jnp.where(active, new, old) for new, old in zip(q_next, q))
        return t + 1, q, balanced, steps + balanced, memory, window

    def body(carry):
        for _ in range(unroll):
            carry = decide(carry)
        return carry

    def running(carry):
        t, _, alive = carry[:3]
        return (t < max_steps) & jnp.any(alive)

    q = tuple(starts[..., i] for i in range(6))
    carry = (jnp.zeros((), jnp.int32), q, jnp.ones(batch, bool), jnp.zeros(batch, jnp.int32),
             controller.init(nets, batch), window)
    decisions, _, _, steps, _, window = jax.lax.while_loop(running, body, carry)
    return Episodes(steps, window.sum(-1) if track_damping else jnp.zeros(batch, starts.dtype), decisions)


def damping_fitness(steps, damping):
    """Gruau et al.'s (1996) fitness of episodes of at most ``GRUAU_STEPS`` decisions (see module doc)."""
    steps = jnp.asarray(steps)
    f1 = steps / GRUAU_STEPS
    valid = (steps >= DAMPING_WINDOW) & (damping > 0)
    f2 = jnp.where(valid, 0.75 / jnp.where(valid, damping, 1.0), 0.0)
    return 0.1 * f1 + 0.9 * f2


def generalization_scores(params: double_pole.DoublePoleParams, controller: Controller, nets, population: int,
                          velocities: bool, action_mode: str = "continuous") -> jax.Array:
    """(population,) int32: from how many of the 625 generalisation start states each controller balances
    ``GENERALIZATION_STEPS`` decisions (every controller's memory starts afresh for each start state)."""
    states = double_pole.generalization_start_states(double_pole.initial_state(params).q.dtype)
    starts = jnp.broadcast_to(states, (population, *states.shape))
    episodes = run_episodes(params, controller, nets, starts, max_steps=GENERALIZATION_STEPS,
                            velocities=velocities, action_mode=action_mode)
    return jnp.sum(episodes.steps >= GENERALIZATION_STEPS, axis=-1)

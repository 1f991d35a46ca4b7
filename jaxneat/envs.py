"""Evaluate a population in a functional JAX environment with the gymnax API, in one jitted call.

The environment is any object with

    env.reset(key, params) -> (obs, state)
    env.step(key, state, action, params) -> (obs, state, reward, done, info)

(gymnax environments, or your own; gymnax 1.x's ``step`` returns ``(obs, state, reward, terminated,
truncated, info)``, also accepted, with done = terminated or truncated). :func:`episode_returns` plays ``num_episodes`` episodes of at most
``max_steps`` steps with every genome of ``nets`` (feed-forward ``Networks`` through ``population_evaluator``,
or ``RecurrentNetworks`` through ``recurrent_step``, their node values reset to zero at the start of every
episode) and gives the (P, episodes) undiscounted returns; :func:`evaluate_episodes` their mean per genome,
ready as a fitness.

- **Keys.** ``key`` is split into one key per episode; with ``shared_episodes=True`` (default) episode ``e`` uses
  the same key for every genome (common random numbers: every genome faces the same start states and noise,
  so selection compares genomes rather than luck), otherwise each genome gets its own episodes. Within an
  episode, ``reset`` gets one subkey and step ``t`` the key ``fold_in(step key, t)``.
- **Done.** Rewards count up to and including the step that returns ``done``; from then on the episode is
  frozen (its environment state, observation and network state stop changing, later rewards count 0), which
  also neutralises the auto-reset that gymnax's ``step`` performs. The loop stops once every episode is
  done (a ``lax.while_loop`` bounded by ``max_steps``), so short episodes cost short time.
- **Actions.** ``action_fn(outputs (O,)) -> action`` maps one genome's outputs to the environment's action.
  The default: ``argmax`` when ``env.action_space(params)`` is discrete (has ``n``; the network needs
  exactly ``n`` outputs), otherwise the outputs themselves (shaped as the action space, clipped to its
  bounds when it has ``low``/``high``). :func:`scaled_action` rescales outputs from the activation's range
  (e.g. the sigmoid's (0, 1)) to a box.
- **Compiles.** ``env``, ``action_fn``, ``num_episodes``, ``max_steps`` and ``shared_episodes`` are static
  (pass the same objects every generation: a module-level function, not a fresh lambda); ``nets`` have
  shapes fixed for a run, so a run compiles this once.

With ``NEAT.run(fitness_fn, ..., with_key=True)`` the fitness gets the generation's key:

    def fitness(nets, key):
        return evaluate_episodes(nets, env, env_params, key, num_episodes=4, max_steps=500)
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import jax
import jax.numpy as jnp

from jaxneat.network import population_evaluator
from jaxneat.network_build import Networks
from jaxneat.recurrent import RecurrentNetworks, recurrent_state, recurrent_step

__all__ = ["episode_returns", "evaluate_episodes", "scaled_action"]


def scaled_action(low, high, output_range: tuple[float, float] = (0.0, 1.0)) -> Callable:
    """An ``action_fn`` mapping outputs linearly from ``output_range`` (the output activation's range) onto
    the box [``low``, ``high``], clipped to it. Build it once (at module level) and reuse it, so the
    compiled code is reused."""
    low, high = jnp.asarray(low, jnp.float32), jnp.asarray(high, jnp.float32)
    lo, hi = map(float, output_range)
    if not hi > lo:
        raise ValueError(f"output_range: expected (low, high) with high > low, got {output_range}")

    def action(outputs):
        fraction = (jnp.reshape(outputs, jnp.shape(low)) - lo) / (hi - lo)
        return jnp.clip(low + fraction * (high - low), low, high)

    return action


def _default_action_fn(env, env_params, num_outputs: int) -> Callable:
    space = env.action_space(env_params) if hasattr(env, "action_space") else None
    if space is not None and hasattr(space, "n"):
        if int(space.n) != num_outputs:
            raise ValueError(f"action_fn: the default argmax needs one output per discrete action; the networks "
                             f"have {num_outputs} outputs and the action space {int(space.n)} actions "
                             "(set num_outputs, or pass an action_fn)")
        return lambda outputs: jnp.argmax(outputs)
    if space is not None and hasattr(space, "low") and hasattr(space, "high"):
        shape = tuple(getattr(space, "shape", ()))
        return lambda outputs: jnp.clip(jnp.reshape(outputs, shape), space.low, space.high)
    return lambda outputs: outputs


def _policy(nets):
    """(initial network state, step) for the population: step(net_state, obs (P, E, I)) -> (net_state,
    outputs (P, E, O)); feed-forward networks carry no state."""
    if isinstance(nets, RecurrentNetworks):
        return (lambda episodes: recurrent_state(nets, (episodes,))), functools.partial(recurrent_step, nets)
    if isinstance(nets, Networks):
        evaluate = population_evaluator(nets)  # built once, outside the episode loop
        return (lambda episodes: jnp.zeros((nets.size, episodes))), lambda net_state, obs: (net_state, evaluate(obs))
    raise TypeError(f"nets: expected jaxneat Networks or RecurrentNetworks, got {type(nets).__name__}")


def _freeze(done, new, old):
    """``new`` where the episode is still running, ``old`` where it was already done (leaves (P, E, ...))."""
    return jax.tree.map(lambda n, o: jnp.where(done.reshape(done.shape + (1,) * (n.ndim - 2)), o, n), new, old)


@functools.partial(jax.jit, static_argnames=("env", "num_episodes", "max_steps", "action_fn", "shared_episodes"))
def episode_returns(nets: Networks | RecurrentNetworks, env, env_params, key, *, num_episodes: int,
                    max_steps: int, action_fn: Callable | None = None, shared_episodes: bool = True) -> jax.Array:
    """Undiscounted return (P, num_episodes) of every genome in every episode (see the module docstring)."""
    if num_episodes < 1 or max_steps < 1:
        raise ValueError(f"num_episodes and max_steps must be >= 1; got {num_episodes} and {max_steps}")
    P = nets.size
    action_fn = action_fn or _default_action_fn(env, env_params, nets.num_outputs)
    keys = jax.random.split(key, num_episodes)
    keys = jnp.broadcast_to(keys, (P, *keys.shape)) if shared_episodes else jax.random.split(key, (P, num_episodes))
    reset_keys, step_keys = jnp.moveaxis(jax.vmap(jax.vmap(jax.random.split))(keys), 2, 0)
    per_episode = lambda f: jax.vmap(jax.vmap(f, in_axes=(0, 0, 0, None)), in_axes=(0, 0, 0, None))

    obs, env_state = jax.vmap(jax.vmap(env.reset, in_axes=(0, None)), in_axes=(0, None))(reset_keys, env_params)
    obs = obs.reshape(P, num_episodes, -1)
    if obs.shape[-1] != nets.num_inputs:
        raise ValueError(f"env: observations have {obs.shape[-1]} values, the networks {nets.num_inputs} inputs")
    init_net_state, policy_step = _policy(nets)

    def env_step(step_key, state, action, params):
        result = env.step(step_key, state, action, params)
        if len(result) == 6:  # (obs, state, reward, terminated, truncated, info): gymnax >= 1.0
            next_obs, next_state, reward, terminated, truncated, _ = result
            done = jnp.logical_or(terminated, truncated)
        else:
            next_obs, next_state, reward, done, _ = result
        return jnp.reshape(next_obs, -1), next_state, jnp.asarray(reward, jnp.float32), jnp.asarray(done, bool)

    def running(carry):
        t, *_, done, _ = carry
        return (t < max_steps) & ~jnp.all(done)

    def body(carry):
        t, obs, env_state, net_state, done, total = carry
        net_state_next, outputs = policy_step(net_state, obs)
        action = jax.vmap(jax.vmap(action_fn))(outputs)
        t_keys = jax.vmap(jax.vmap(lambda k: jax.random.fold_in(k, t)))(step_keys)
        obs_next, env_state_next, reward, done_now = per_episode(env_step)(t_keys, env_state, action, env_params)
        total = total + jnp.where(done, 0.0, reward)
        obs, env_state, net_state = _freeze(done, (obs_next, env_state_next, net_state_next),
                                            (obs, env_state, net_state))
        return t + 1, obs, env_state, net_state, done | done_now, total

    done = jnp.zeros((P, num_episodes), bool)
    carry = (jnp.int32(0), obs, env_state, init_net_state(num_episodes), done, jnp.zeros((P, num_episodes)))
    return jax.lax.while_loop(running, body, carry)[-1]


@functools.partial(jax.jit, static_argnames=("env", "num_episodes", "max_steps", "action_fn", "shared_episodes"))
def evaluate_episodes(nets: Networks | RecurrentNetworks, env, env_params, key, *, num_episodes: int,
                      max_steps: int, action_fn: Callable | None = None, shared_episodes: bool = True) -> jax.Array:
    """Mean undiscounted return (P,) of every genome over ``num_episodes`` episodes: a fitness for
    ``NEAT.run(..., with_key=True)`` (see the module docstring; arguments as for :func:`episode_returns`)."""
    return jnp.mean(episode_returns(nets, env, env_params, key, num_episodes=num_episodes, max_steps=max_steps,
                                    action_fn=action_fn, shared_episodes=shared_episodes), axis=1)

"""jaxneat.envs against a plain-Python loop over genomes, episodes and steps (with the plain-Python network
evaluators), done masking in closed form, one compile per run, and the generation key of NEAT.run."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxneat import (
    NEAT, NEATConfig, episode_returns, evaluate_episodes, forward_population, load_checkpoint, save_checkpoint,
    scaled_action,
)
from test_network import reference_forward
from test_recurrent import reference_outputs, reference_step


class PointMass:
    """A point on a line pushed towards a goal: obs (goal - x, x), action (1,) a velocity in [-1, 1] (times
    0.2 per step) plus noise; reward max(0, 1 - |goal - x|); done within 0.05 of the goal or after ``limit``
    steps. Like gymnax, ``step`` resets the episode itself when it ends (what the helper must neutralise)."""

    def __init__(self, limit=30):
        self.limit = limit
        self.traces = 0  # a Python side effect: counts the traces of the helper's loop body

    def _obs(self, state, goal):
        return jnp.stack([goal - state["x"], state["x"]])

    def reset(self, key, goal):
        state = {"x": jax.random.uniform(key, (), minval=-1.0, maxval=1.0), "t": jnp.int32(0)}
        return self._obs(state, goal), state

    def step(self, key, state, action, goal):
        self.traces += 1
        noise_key, reset_key = jax.random.split(key)
        x = state["x"] + 0.2 * jnp.clip(action[0], -1, 1) + 0.02 * jax.random.normal(noise_key)
        moved = {"x": x, "t": state["t"] + 1}
        distance = jnp.abs(goal - x)
        done = (distance < 0.05) | (moved["t"] >= self.limit)
        _, fresh = self.reset(reset_key, goal)
        next_state = jax.tree.map(lambda f, m: jnp.where(done, f, m), fresh, moved)
        return self._obs(next_state, goal), next_state, jnp.maximum(0.0, 1.0 - distance), done, {}


class Recall:
    """A memory task: a cue of +-1 is shown at the first step only (then 0); after ``length`` steps the episode
    ends with reward 1 - |action - cue| / 2, 0 before. A feed-forward network cannot score above chance."""

    length = 4

    def reset(self, key, params):
        cue = jnp.where(jax.random.bernoulli(key), 1.0, -1.0)
        return cue[None], {"cue": cue, "t": jnp.int32(0)}

    def step(self, key, state, action, params):
        t = state["t"] + 1
        done = t >= self.length
        reward = jnp.where(done, 1.0 - jnp.abs(action[0] - state["cue"]) / 2, 0.0)
        return jnp.zeros(1), {"cue": state["cue"], "t": t}, reward, done, {}


class Counter:
    """Reward 1 per step; the episode ends after a length drawn from the reset key in 1..8 (closed form)."""

    def reset(self, key, params):
        return jnp.zeros(1), {"t": jnp.int32(0), "length": jax.random.randint(key, (), 1, 9)}

    def step(self, key, state, action, params):
        t = state["t"] + 1
        # After the end the state would keep counting and paying: a frozen episode must not see it.
        return jnp.zeros(1), {"t": t, "length": state["length"]}, jnp.float32(1.0), t >= state["length"], {}


class TruncatedCounter(Counter):
    """``Counter`` with gymnax 1.x's step: (obs, state, reward, terminated, truncated, info), ended by truncation."""

    def step(self, key, state, action, params):
        obs, state, reward, done, info = super().step(key, state, action, params)
        return obs, state, reward, jnp.bool_(False), done, info


def evolved_state(neat, generations=6, seed=0):
    """A population with hidden nodes and extra connections (random fitness drives the topology mutations)."""
    state = neat.init(seed)
    rng = np.random.default_rng(seed)
    for _ in range(generations):
        state, _ = neat.tell(state, rng.uniform(0, 1, neat.config.pop_size))
    return state


def point_mass_neat(pop_size=12):
    return NEAT(NEATConfig.preset("paper", num_inputs=2, num_outputs=1, pop_size=pop_size,
                                  output_activation="tanh", node_add_prob=0.4, conn_add_prob=0.6))


def reference_returns(env, params, key, num_episodes, max_steps, policy):
    """Plain-Python loop over episodes and steps with the helper's key scheme, for one genome: ``policy()``
    gives a fresh ``act(obs) -> action`` per episode (its own memory). The environment functions are jitted
    one call at a time; the loop, the done handling and the networks are Python."""
    reset, step = jax.jit(env.reset), jax.jit(env.step)
    returns = []
    for episode_key in jax.random.split(key, num_episodes):
        reset_key, step_key = jax.random.split(episode_key)
        obs, state = reset(reset_key, params)
        act, total = policy(), 0.0
        for t in range(max_steps):
            action = jnp.asarray(act(np.asarray(obs)), jnp.float32)
            obs, state, reward, done, _ = step(jax.random.fold_in(step_key, t), state, action, params)
            total += float(reward)
            if bool(done):
                break
        returns.append(total)
    return np.array(returns)


def test_feed_forward_returns_match_a_plain_python_loop():
    neat = point_mass_neat()
    state = evolved_state(neat)
    assert state.population.hidden_count().max() >= 1
    env, goal, key = PointMass(limit=25), jnp.float32(0.3), jax.random.PRNGKey(7)
    got = np.asarray(episode_returns(neat.networks(state), env, goal, key, num_episodes=3, max_steps=20))
    pop = state.population
    want = np.array([reference_returns(env, goal, key, 3, 20, lambda p=p: lambda obs: reference_forward(pop, p, obs))
                     for p in range(pop.size)])
    # float32 network and state against the float64 reference: each of the <= 20 rewards is off by about
    # 1e-6 (the position's rounding, accumulated over the steps), so the sum is off by far less than 1e-4.
    np.testing.assert_allclose(got, want, atol=1e-4)
    assert np.ptp(got) > 0.1  # the genomes do act differently
    mean = evaluate_episodes(neat.networks(state), env, goal, key, num_episodes=3, max_steps=20)
    np.testing.assert_allclose(np.asarray(mean), got.mean(axis=1), rtol=1e-6)  # float32 mean of 3 values


def test_recurrent_returns_match_a_plain_python_loop_with_the_state_reset_per_episode():
    neat = NEAT(NEATConfig.preset("paper", num_inputs=1, num_outputs=1, pop_size=16, feed_forward=False,
                                  output_activation="tanh", node_add_prob=0.3, conn_add_prob=0.6))
    state = evolved_state(neat, generations=8)
    pop = state.population
    env, key = Recall(), jax.random.PRNGKey(3)

    def policy(p):
        values = [0.0] * pop.node_capacity  # every episode starts from zero node values

        def act(obs):
            nonlocal values
            values = reference_step(pop, p, values, obs)
            return reference_outputs(pop, p, values)
        return act

    got = np.asarray(episode_returns(neat.networks(state), env, None, key, num_episodes=6, max_steps=10))
    want = np.array([reference_returns(env, None, key, 6, 10, lambda p=p: policy(p)) for p in range(pop.size)])
    np.testing.assert_allclose(got, want, atol=1e-5)  # one reward per episode from a few float32 steps
    assert np.ptp(got) > 0.01


def test_done_masks_rewards_and_freezes_the_episode():
    neat = NEAT(NEATConfig.preset("paper", num_inputs=1, num_outputs=1, pop_size=5))
    nets = neat.networks(neat.init(0))
    env, key = Counter(), jax.random.PRNGKey(0)
    lengths = np.array([int(env.reset(k, None)[1]["length"]) for k in
                        [jax.random.split(e)[0] for e in jax.random.split(key, 16)]])
    assert len(set(lengths)) > 3
    returns = np.asarray(episode_returns(nets, env, None, key, num_episodes=16, max_steps=20))
    np.testing.assert_array_equal(returns, np.broadcast_to(lengths, (5, 16)))  # small integers: exact
    capped = np.asarray(episode_returns(nets, env, None, key, num_episodes=16, max_steps=4))
    np.testing.assert_array_equal(capped, np.broadcast_to(np.minimum(lengths, 4), (5, 16)))
    six = np.asarray(episode_returns(nets, TruncatedCounter(), None, key, num_episodes=16, max_steps=20))
    np.testing.assert_array_equal(six, returns)
    own = np.asarray(episode_returns(nets, env, None, key, num_episodes=16, max_steps=20, shared_episodes=False))
    assert not (own == own[0]).all()  # each genome its own episodes


def without_timings(history):
    return [{k: v for k, v in info.items() if not k.endswith("_seconds")} for info in history]


def test_a_run_compiles_the_helper_once_and_gets_a_new_reproducible_key_every_generation(tmp_path):
    neat = point_mass_neat(pop_size=30)
    env, goal = PointMass(), jnp.float32(0.3)

    def runner():
        keys = []

        def fitness(nets, key):
            keys.append(np.asarray(key))
            return evaluate_episodes(nets, env, goal, key, num_episodes=2, max_steps=30)
        return fitness, keys

    fitness, keys = runner()
    result = neat.run(fitness, generations=6, reporters=[], seed=1, with_key=True)
    assert env.traces == 1  # traced once: the networks' shapes and the static arguments do not change
    assert len({k.tobytes() for k in keys}) == 6
    assert [h["grown_nodes"] + h["grown_conns"] for h in result.history] == [0] * 6

    again, again_keys = runner()
    repeat = neat.run(again, generations=6, reporters=[], seed=1, with_key=True)
    assert without_timings(repeat.history) == without_timings(result.history)
    np.testing.assert_array_equal(again_keys, keys)
    other, other_keys = runner()
    neat.run(other, generations=1, reporters=[], seed=2, with_key=True)
    assert other_keys[0].tobytes() != keys[0].tobytes()

    first, first_keys = runner()
    part = neat.run(first, generations=3, reporters=[], seed=1, with_key=True)
    save_checkpoint(tmp_path / "run.npz", part.state)
    rest, rest_keys = runner()
    resumed = neat.run(rest, generations=3, reporters=[], state=load_checkpoint(tmp_path / "run.npz"), with_key=True)
    np.testing.assert_array_equal(first_keys + rest_keys, keys)
    assert without_timings(resumed.history) == without_timings(result.history)
    assert env.traces == 1


@dataclasses.dataclass(frozen=True)
class Discrete:
    n: int


class Choice(Counter):
    """Rewards the action index: checks that the default action is the argmax of the outputs."""

    def action_space(self, params):
        return Discrete(2)

    def step(self, key, state, action, params):
        obs, state, _, done, info = super().step(key, state, action, params)
        return obs, state, action.astype(jnp.float32), done, info


def test_default_action_is_argmax_for_a_discrete_space_and_scaled_action_maps_the_range():
    neat = NEAT(NEATConfig.preset("paper", num_inputs=1, num_outputs=2, pop_size=6))
    nets = neat.networks(evolved_state(neat, 2))
    returns = np.asarray(episode_returns(nets, Choice(), None, jax.random.PRNGKey(0), num_episodes=1, max_steps=1))
    # The observation is 0, so the outputs are those of a zero input, one step each.
    outputs = np.asarray(forward_population(nets, jnp.zeros((1, 1))))[:, 0]
    np.testing.assert_array_equal(returns[:, 0], np.argmax(outputs, axis=1))
    one_output = NEAT(NEATConfig.preset("paper", num_inputs=1, num_outputs=1, pop_size=6))
    with pytest.raises(ValueError, match="1 outputs and the action space 2 actions"):
        episode_returns(one_output.networks(one_output.init(0)), Choice(), None, jax.random.PRNGKey(0),
                        num_episodes=1, max_steps=1)
    scale = scaled_action(jnp.array([-2.0, 0.0]), jnp.array([2.0, 10.0]))
    np.testing.assert_allclose(scale(jnp.array([0.25, 1.5])), [-1.0, 10.0])  # linear from (0, 1), clipped

"""experiments.envs.cart_pole against the double pole model's single-pole limit (itself checked against the
Euler-Lagrange equations in test_double_pole), the Euler step in closed form for a massless pole, the episode
bounds and time limit, and the cart-pole bench's MLP episodes against jaxneat.envs' (same keys, same
episodes)."""

import jax
import jax.numpy as jnp
import numpy as np

from experiments.bench.cartpole import mlp_episode_return, mlp_zeros
from experiments.envs import double_pole as dp
from experiments.envs.cart_pole import CartPole, CartPoleParams, CartPoleState, accelerations
from jaxneat import NEAT, NEATConfig, episode_returns

ENV = CartPole()


def test_accelerations_are_the_double_pole_model_with_one_massless_frictionless_pole():
    p = CartPoleParams()
    single = dp.DoublePoleParams(mass_2=1e-12, hinge_friction=0.0, cart_mass=p.cart_mass, mass_1=p.pole_mass,
                                 half_length_1=p.half_length, gravity=p.gravity)
    rng = np.random.default_rng(0)
    with jax.enable_x64(True):
        for _ in range(20):
            q = rng.uniform([-2, -2, -0.6, -3, -0.6, -3], [2, 2, 0.6, 3, 0.6, 3])
            force = rng.uniform(-10, 10)
            want_x, want_theta, _ = dp.accelerations(single, jnp.asarray(q), force)
            got_x, got_theta = accelerations(p, jnp.asarray(q[2]), jnp.asarray(q[3]), force)
            # the short pole's 1e-12 kg changes the cart's effective mass by about that relative amount
            np.testing.assert_allclose([float(got_x), float(got_theta)], [float(want_x), float(want_theta)],
                                       rtol=1e-9, atol=1e-9)


def run(params, state, actions):
    def body(state, action):
        obs, state, reward, done, info = ENV.step(None, state, action, params)
        return state, (obs, reward, done, info["fallen"])
    return jax.lax.scan(body, state, jnp.asarray(actions))[1]


def at_rest(theta=0.0, x=0.0, theta_dot=0.0):
    return CartPoleState(jnp.float32(x), jnp.float32(0.0), jnp.float32(theta), jnp.float32(theta_dot),
                         jnp.int32(0))


def test_explicit_euler_of_a_cart_without_pole_mass_in_closed_form():
    # Without pole mass the cart is a free mass under F = +10 N: explicit Euler from rest gives
    # x_dot_n = n dt a and x_n = dt^2 a n (n - 1) / 2 with a = F / m_c (positions from the old velocities).
    p = CartPoleParams(pole_mass=0.0)
    n = np.arange(1, 41)
    obs, reward, done, _ = run(p, at_rest(), np.ones(40, np.int32))
    a = p.force_magnitude / p.cart_mass
    np.testing.assert_allclose(obs[:, 1], n * p.dt * a, rtol=1e-5)  # float32, 40 additions
    np.testing.assert_allclose(obs[:, 0], p.dt ** 2 * a * n * (n - 1) / 2, rtol=1e-5, atol=1e-7)
    # The massless pole is left behind (tips to -x) and passes the angle limit before the cart leaves the
    # track; done is exactly "outside either bound" at every step (the environment does not reset itself).
    outside = (np.abs(obs[:, 0]) > p.position_limit) | (np.abs(obs[:, 2]) > p.angle_limit)
    assert float(obs[-1, 0]) > p.position_limit and float(obs[-1, 2]) < -p.angle_limit and not outside[0]
    np.testing.assert_array_equal(np.asarray(done), outside)
    np.testing.assert_array_equal(np.asarray(reward), 1.0)


def test_upright_pole_without_force_stays_until_the_time_limit_and_bounds_are_strict():
    p = CartPoleParams(force_magnitude=0.0)
    obs, reward, done, fallen = run(p, at_rest(), np.zeros(p.max_steps, np.int32))
    np.testing.assert_array_equal(np.asarray(obs), 0.0)  # sin(0) = 0: an exact equilibrium
    np.testing.assert_array_equal(np.asarray(done), np.arange(p.max_steps) == p.max_steps - 1)
    assert not np.asarray(fallen).any() and float(reward.sum()) == p.max_steps
    for sign in (1.0, -1.0):  # 1e-3 rad/s moves the pole by 2e-5 rad in a step: across the limit or not
        for offset, falls in ((-1e-5, True), (-3e-5, False)):
            theta = sign * (p.angle_limit + offset)
            _, _, done, fallen = run(p, at_rest(theta, theta_dot=sign * 1e-3), np.zeros(1, np.int32))
            assert bool(done[0]) == bool(fallen[0]) == falls


def test_bench_mlp_plays_the_episodes_of_jaxneat_envs():
    """A zero MLP and a zero-weight NEAT population both always push left (argmax of equal outputs is action
    0), so with the same keys they must see the same start states and return the same episode lengths."""
    params, key, episodes = ENV.default_params, jax.random.PRNGKey(5), 8
    neat = NEAT(NEATConfig.preset("paper", num_inputs=4, num_outputs=2, pop_size=4))
    state = neat.init(0)
    state.population.conn_weight[:] = 0.0
    neat_returns = np.asarray(episode_returns(neat.networks(state), ENV, params, key, num_episodes=episodes,
                                              max_steps=500))
    weights = mlp_zeros(4, 2)
    mlp_returns = np.asarray(jax.jit(jax.vmap(lambda k: mlp_episode_return(weights, ENV, params, k)))(
        jax.random.split(key, episodes)))
    assert len(set(mlp_returns.tolist())) > 1  # the start states differ between episodes and matter
    # Whole steps of the same deterministic dynamics and actions: a difference would be a different start.
    np.testing.assert_array_equal(neat_returns, np.broadcast_to(mlp_returns, neat_returns.shape))

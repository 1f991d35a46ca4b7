"""Cart-pole (Barto, Sutton & Anderson 1983) as pure JAX functions with the gymnax API and the constants of
Gym's ``CartPole-v1``: a stand-in for gymnax's environment where gymnax is not installed.

A cart on a frictionless track carries one pole (a uniform rod, moment of inertia 4/3 m l^2 about its
hinge); every step the controller pushes the cart with +10 N or -10 N. With ``M = m_c + m_p`` the total mass,
``l`` the pole's half-length and ``F`` the force (N):

    a           = (F + m_p l theta_dot^2 sin(theta)) / M
    theta_ddot  = (g sin(theta) - cos(theta) a) / (l (4/3 - m_p cos^2(theta) / M))
    x_ddot      = a - m_p l theta_ddot cos(theta) / M

integrated with the explicit Euler step of 0.02 s (positions from the old velocities). The state ``(x,
x_dot, theta, theta_dot)`` (m, m/s, rad from vertical, rad/s) starts uniform in [-0.05, 0.05] each; the
observation is the state. Reward 1 per step, the last one included; the episode ends once |x| > 2.4 m or
|theta| > 12 degrees, or after 500 steps.

API (as gymnax's, without its automatic reset: ``jaxneat.envs`` freezes finished episodes anyway):

    obs, state = env.reset(key, params)
    obs, state, reward, done, info = env.step(key, state, action, params)   # action 0 (left) or 1 (right)
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

__all__ = ["CartPole", "CartPoleParams", "CartPoleState", "Discrete", "accelerations"]


class CartPoleParams(NamedTuple):
    """Constants (SI units) of Gym's and gymnax's ``CartPole-v1``."""

    gravity: float = 9.8  # m/s^2
    cart_mass: float = 1.0  # kg
    pole_mass: float = 0.1  # kg
    half_length: float = 0.5  # m, hinge to the pole's centre of mass
    force_magnitude: float = 10.0  # N, either push
    dt: float = 0.02  # s, one Euler step
    angle_limit: float = 12.0 * math.pi / 180.0  # rad
    position_limit: float = 2.4  # m
    max_steps: int = 500  # steps until truncation


class CartPoleState(NamedTuple):
    x: jax.Array  # m
    x_dot: jax.Array  # m/s
    theta: jax.Array  # rad, positive = leaning to +x
    theta_dot: jax.Array  # rad/s
    time: jax.Array  # () int32, steps taken


class Discrete(NamedTuple):
    """A discrete action space of ``n`` actions (what ``jaxneat.envs`` reads for its default argmax)."""

    n: int


def accelerations(params: CartPoleParams, theta, theta_dot, force):
    """(x_ddot (m/s^2), theta_ddot (rad/s^2)) under ``force`` (N); elementwise on arrays of any shape."""
    total_mass = params.cart_mass + params.pole_mass
    sin, cos = jnp.sin(theta), jnp.cos(theta)
    a = (force + params.pole_mass * params.half_length * theta_dot ** 2 * sin) / total_mass
    theta_ddot = (params.gravity * sin - cos * a) / (
        params.half_length * (4.0 / 3.0 - params.pole_mass * cos ** 2 / total_mass))
    x_ddot = a - params.pole_mass * params.half_length * theta_ddot * cos / total_mass
    return x_ddot, theta_ddot


class CartPole:
    """The environment object (stateless; one instance can serve every run, as a static jit argument)."""

    name = "cart-pole (built in)"

    @property
    def default_params(self) -> CartPoleParams:
        return CartPoleParams()

    def action_space(self, params: CartPoleParams | None = None) -> Discrete:
        return Discrete(2)

    def reset(self, key, params: CartPoleParams):
        x, x_dot, theta, theta_dot = jax.random.uniform(key, (4,), minval=-0.05, maxval=0.05)
        state = CartPoleState(x, x_dot, theta, theta_dot, jnp.zeros((), jnp.int32))
        return self.observation(state), state

    def step(self, key, state: CartPoleState, action, params: CartPoleParams):
        del key  # deterministic dynamics
        force = jnp.where(action > 0, params.force_magnitude, -params.force_magnitude)
        x_ddot, theta_ddot = accelerations(params, state.theta, state.theta_dot, force)
        state = CartPoleState(state.x + params.dt * state.x_dot, state.x_dot + params.dt * x_ddot,
                              state.theta + params.dt * state.theta_dot, state.theta_dot + params.dt * theta_ddot,
                              state.time + 1)
        fallen = (jnp.abs(state.x) > params.position_limit) | (jnp.abs(state.theta) > params.angle_limit)
        done = fallen | (state.time >= params.max_steps)
        return self.observation(state), state, jnp.float32(1.0), done, {"fallen": fallen}

    @staticmethod
    def observation(state: CartPoleState) -> jax.Array:
        return jnp.stack([state.x, state.x_dot, state.theta, state.theta_dot])

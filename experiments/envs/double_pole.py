"""Double pole balancing on a cart (Wieland 1991), as pure JAX functions in a gymnax-style API.

A cart on a straight track of 4.8 m carries two poles of different lengths on frictional hinges; a controller
pushes the cart with a force of at most 10 N and must keep both poles within 36 degrees of vertical and the
cart on the track. The task as set by the NEAT paper (Stanley & Miikkulainen 2002, section 5), whose
reference simulator (written by F. Gomez from Wieland's equations) fixes the constants below.

State ``q = (x, x_dot, theta1, theta1_dot, theta2, theta2_dot)``: cart position (m, positive to the right)
and velocity (m/s), pole angles from vertical (rad, positive = leaning to +x) and angular velocities (rad/s);
pole 1 is the long one. With ``F`` the force on the cart (N), ``g`` the gravitational acceleration, and for
each pole ``i`` its mass ``m_i``, half-length ``l_i`` and the hinge friction ``mu_p``:

    hinge_i     = mu_p * theta_i_dot / (m_i * l_i)
    F_eff_i     = m_i * l_i * theta_i_dot**2 * sin(theta_i) + 3/4 * m_i * cos(theta_i) * (hinge_i - g * sin(theta_i))
    m_eff_i     = m_i * (1 - 3/4 * cos(theta_i)**2)
    x_ddot      = (F - mu_c * sgn(x_dot) + sum_i F_eff_i) / (M + sum_i m_eff_i)
    theta_i_ddot = -3 / (4 * l_i) * (x_ddot * cos(theta_i) - g * sin(theta_i) + hinge_i)

(the literature writes ``+ g sin`` with ``g = -9.8``; here ``g = +9.8`` and the sign is explicit). Without
friction these are the Euler-Lagrange equations of a cart with two uniform rods on hinges (moment of inertia
4/3 m l^2 about the hinge). The state is integrated with fourth-order Runge-Kutta at 0.01 s, two steps per
decision (force held), so a decision is 0.02 s and 100,000 decisions are 2,000 s of simulated time.

Constants (``DoublePoleParams``; the same list with more detail is in ``docs/double_pole.md``):

| field | value | source |
|---|---|---|
| gravity | 9.8 m/s^2 | Wieland (1991); NEAT reference code (``GRAVITY = -9.8`` in its sign convention) |
| cart_mass | 1.0 kg | Wieland (1991); Stanley & Miikkulainen (2002) sec. 5 |
| mass_1, mass_2 | 0.1, 0.01 kg | Wieland (1991); NEAT paper; NEAT and ESP reference code |
| half_length_1, half_length_2 | 0.5, 0.05 m (poles 1.0 and 0.1 m long) | same |
| hinge_friction mu_p | 2e-6 N m s | NEAT reference code and Gomez's ESP code (``MUP = 0.000002``) |
| cart_friction mu_c | 0 N (default) | the NEAT reference code declares ``MUC = 0.0005`` but never applies it; Gomez's ESP code applies 0.0005 N * sgn(x_dot), with sgn(0) = +1 (``ESP_CART_FRICTION``) |
| force_magnitude | 10 N | Wieland (1991); NEAT paper |
| dt, substeps | 0.01 s, 2 RK4 steps per decision | NEAT and ESP reference code |
| track_half_length | 2.4 m | NEAT paper (4.8 m track) |
| failure_angle | 36 deg | NEAT paper; the reference code's constant is 0.628329 rad, 1.1e-5 rad above 36 deg |
| initial_angle | 0.07 rad (4.0 deg), long pole only | NEAT reference code (0.07); Gomez's ESP code takes the angle as an argument (4.5 deg is the value attributed to Gomez's experiments; not checked against his papers here): ``DoublePoleParams(initial_angle=math.radians(4.5))`` |
| max_steps | 100,000 decisions | NEAT paper (success criterion) |

API (gymnax style: explicit keys, the static model ``params`` last, no automatic reset):

    obs, state = reset(key, params)                                   # obs: the physical state q (6,)
    obs, state, reward, done, info = step(key, state, action, params)  # action in [-1, 1]: F = action * 10 N

``reward`` is 1 for a decision that leaves the system within bounds, else 0; ``done`` when it failed or
``max_steps`` decisions are done. ``network_inputs`` scales the state for a network as the NEAT reference code
does. Computations run in the dtype of the state (float32 by default; float64 under ``jax.enable_x64``).
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

__all__ = [
    "DoublePoleParams", "DoublePoleState", "ESP_CART_FRICTION", "GENERALIZATION_GRID", "INPUT_SCALE",
    "accelerations", "damping_term", "decision_components", "decision_step", "generalization_start_states", "initial_state",
    "network_inputs", "out_of_bounds", "reset", "rk4_step", "state_derivative", "step",
]

ESP_CART_FRICTION = 0.0005  # N: the cart-track friction applied by Gomez's ESP code (not by NEAT's)


@dataclasses.dataclass(frozen=True)
class DoublePoleParams:
    """Constants of the double-pole cart (SI units); sources in the module docstring."""

    gravity: float = 9.8  # m/s^2, magnitude
    cart_mass: float = 1.0  # kg
    mass_1: float = 0.1  # kg, long pole
    mass_2: float = 0.01  # kg, short pole
    half_length_1: float = 0.5  # m (the long pole is 1 m long)
    half_length_2: float = 0.05  # m
    hinge_friction: float = 2e-6  # N m s, mu_p: torque per rad/s at each pole's hinge
    cart_friction: float = 0.0  # N, mu_c: Coulomb friction of the cart on the track
    force_magnitude: float = 10.0  # N: action +-1
    dt: float = 0.01  # s, one RK4 step
    track_half_length: float = 2.4  # m
    failure_angle: float = math.radians(36.0)  # rad
    initial_angle: float = 0.07  # rad, long pole at reset
    max_steps: int = 100_000  # decisions until success
    substeps: int = 2  # RK4 steps per decision (static)


jax.tree_util.register_dataclass(
    DoublePoleParams,
    data_fields=[f.name for f in dataclasses.fields(DoublePoleParams) if f.name != "substeps"],
    meta_fields=["substeps"],
)


class DoublePoleState(NamedTuple):
    q: jax.Array  # (6,) x, x_dot, theta1, theta1_dot, theta2, theta2_dot
    time: jax.Array  # () int32, decisions taken


# Inputs for a network, as in the NEAT reference code: x / 4.8 m, x_dot / 2 m/s, theta / 0.52 rad,
# theta_dot / 2 rad/s (in the same order as q). Its bias input (0.5) is left to the network's own bias.
INPUT_SCALE = (4.8, 2.0, 0.52, 2.0, 0.52, 2.0)
_POSITIONS = (0, 2, 4)  # x, theta1, theta2: the inputs without velocities (Gruau et al. 1996)

# Generalisation test (Gruau, Whitley & Pyeatt 1996; NEAT paper; NEAT and ESP reference code): each of x,
# x_dot, theta1, theta1_dot takes the 5 values lower + fraction * span below, 5^4 = 625 start states, the
# short pole upright and at rest. Spans: x +-2.16 m, x_dot +-1.35 m/s, theta1 +-3.6 deg, theta1_dot +-8.6 deg/s.
GENERALIZATION_GRID = (0.05, 0.25, 0.5, 0.75, 0.95)
_GENERALIZATION_HALF_SPANS = (2.16, 1.35, 0.06283152, 0.15009752)


def _pole(params: DoublePoleParams, theta, theta_dot, mass, half_length):
    """One pole's hinge term (m/s^2), effective force (N), effective mass (kg) and sin, cos."""
    sin, cos = jnp.sin(theta), jnp.cos(theta)
    hinge = params.hinge_friction * theta_dot / (mass * half_length)
    effective_force = mass * half_length * theta_dot ** 2 * sin + 0.75 * mass * cos * (hinge - params.gravity * sin)
    effective_mass = mass * (1.0 - 0.75 * cos ** 2)
    return hinge, effective_force, effective_mass, sin, cos


def _accelerations(params: DoublePoleParams, x_dot, theta1, theta1_dot, theta2, theta2_dot, force):
    # Elementwise on arrays of any (common) shape, so that a population's episodes fuse into few kernels.
    g = params.gravity
    hinge1, force1, mass1, sin1, cos1 = _pole(params, theta1, theta1_dot, params.mass_1, params.half_length_1)
    hinge2, force2, mass2, sin2, cos2 = _pole(params, theta2, theta2_dot, params.mass_2, params.half_length_2)
    # Coulomb friction with the ESP code's sgn(0) = +1 (it only acts when cart_friction > 0).
    friction = params.cart_friction * jnp.where(x_dot >= 0, 1.0, -1.0).astype(x_dot.dtype)
    x_ddot = (force - friction + force1 + force2) / (params.cart_mass + mass1 + mass2)
    theta1_ddot = -0.75 / params.half_length_1 * (x_ddot * cos1 - g * sin1 + hinge1)
    theta2_ddot = -0.75 / params.half_length_2 * (x_ddot * cos2 - g * sin2 + hinge2)
    return x_ddot, theta1_ddot, theta2_ddot


def _derivative(params: DoublePoleParams, q: tuple, force) -> tuple:
    x_ddot, theta1_ddot, theta2_ddot = _accelerations(params, *q[1:], force)
    return q[1], x_ddot, q[3], theta1_ddot, q[5], theta2_ddot


def _rk4(params: DoublePoleParams, q: tuple, force) -> tuple:
    h = params.dt

    def shifted(k, scale):
        return tuple(a + scale * b for a, b in zip(q, k))

    k1 = _derivative(params, q, force)
    k2 = _derivative(params, shifted(k1, 0.5 * h), force)
    k3 = _derivative(params, shifted(k2, 0.5 * h), force)
    k4 = _derivative(params, shifted(k3, h), force)
    return tuple(a + h / 6.0 * (b1 + 2.0 * b2 + 2.0 * b3 + b4) for a, b1, b2, b3, b4 in zip(q, k1, k2, k3, k4))


def _components(q) -> tuple:
    q = jnp.asarray(q)
    if q.shape[-1:] != (6,):
        raise ValueError(f"the state q must have a last axis of 6, got shape {q.shape}")
    return tuple(q[..., i] for i in range(6))


def accelerations(params: DoublePoleParams, q, force):
    """(x_ddot (m/s^2), theta1_ddot, theta2_ddot (rad/s^2)) of state(s) ``q`` (..., 6) under ``force`` (N)."""
    return _accelerations(params, *_components(q)[1:], jnp.asarray(force, jnp.asarray(q).dtype))


def state_derivative(params: DoublePoleParams, q, force):
    """dq/dt (..., 6) of state(s) ``q`` (..., 6) under ``force`` (N)."""
    q = jnp.asarray(q)
    return jnp.stack(_derivative(params, _components(q), jnp.asarray(force, q.dtype)), axis=-1)


def rk4_step(params: DoublePoleParams, q, force):
    """One classical fourth-order Runge-Kutta step of ``params.dt`` seconds with the force (N) held."""
    q = jnp.asarray(q)
    return jnp.stack(_rk4(params, _components(q), jnp.asarray(force, q.dtype)), axis=-1)


def decision_components(params: DoublePoleParams, q: tuple, action) -> tuple:
    """``decision_step`` on the state as a tuple of its 6 component arrays (any common shape)."""
    force = jnp.clip(action, -1.0, 1.0) * params.force_magnitude
    for _ in range(params.substeps):
        q = _rk4(params, q, force)
    return q


def decision_step(params: DoublePoleParams, q, action):
    """The state(s) (..., 6) after one decision: ``params.substeps`` RK4 steps at force
    ``clip(action, -1, 1) * 10 N`` (action of shape ``q.shape[:-1]``)."""
    q = jnp.asarray(q)
    return jnp.stack(decision_components(params, _components(q), jnp.asarray(action, q.dtype)), axis=-1)


def out_of_bounds(params: DoublePoleParams, q):
    """True where the cart has left the track or a pole has passed the failure angle (strict bounds), or
    the state is not finite (e.g. a NaN action); ``q`` (..., 6) or a tuple of its 6 components."""
    x, x_dot, theta1, theta1_dot, theta2, theta2_dot = q if isinstance(q, tuple) else _components(q)
    within = ((jnp.abs(x) <= params.track_half_length) & (jnp.abs(theta1) <= params.failure_angle)
              & (jnp.abs(theta2) <= params.failure_angle))
    return ~(within & jnp.isfinite(x_dot) & jnp.isfinite(theta1_dot) & jnp.isfinite(theta2_dot))


def damping_term(q):
    """|x| + |x_dot| + |theta1| + |theta1_dot| in SI units: the per-step term of Gruau et al.'s (1996)
    anti-oscillation fitness (summed over the last 100 decisions); ``q`` (..., 6) or its 6 components."""
    x, x_dot, theta1, theta1_dot = (q if isinstance(q, tuple) else _components(q))[:4]
    return jnp.abs(x) + jnp.abs(x_dot) + jnp.abs(theta1) + jnp.abs(theta1_dot)


def network_inputs(q, velocities: bool):
    """The network's inputs (..., 6) for state(s) ``q`` (..., 6) or its 6 components: the state scaled by
    ``INPUT_SCALE``, or with ``velocities=False`` (..., 3): x, theta1, theta2 (the non-Markovian task)."""
    q = q if isinstance(q, tuple) else _components(q)
    kept = range(6) if velocities else _POSITIONS
    return jnp.stack([q[i] / INPUT_SCALE[i] for i in kept], axis=-1)


def initial_state(params: DoublePoleParams, q=None, dtype=None) -> DoublePoleState:
    """The state at time 0: ``q`` (6,) if given, else the standard start (long pole at ``initial_angle``)."""
    if q is None:
        q = jnp.zeros(6, dtype or jnp.asarray(0.0).dtype).at[2].set(params.initial_angle)
    q = jnp.asarray(q, dtype)
    if q.shape != (6,):
        raise ValueError(f"initial_state: q must have shape (6,), got {q.shape}")
    return DoublePoleState(q, jnp.zeros((), jnp.int32))


def reset(key, params: DoublePoleParams):
    """The standard start (deterministic; ``key`` is unused and kept for the gymnax signature)."""
    del key
    state = initial_state(params)
    return state.q, state


def step(key, state: DoublePoleState, action, params: DoublePoleParams):
    """One decision: ``(obs, state, reward, done, info)``; ``info`` has ``failed`` and ``damping_term``."""
    del key
    q = decision_step(params, state.q, action)
    time = state.time + 1
    failed = out_of_bounds(params, q)
    reward = jnp.where(failed, 0.0, 1.0).astype(q.dtype)
    done = failed | (time >= params.max_steps)
    return q, DoublePoleState(q, time), reward, done, {"failed": failed, "damping_term": damping_term(q)}


def generalization_start_states(dtype=None) -> jax.Array:
    """The 625 start states (625, 6) of the generalisation test, x varying slowest, theta1_dot fastest."""
    grid = jnp.asarray(GENERALIZATION_GRID, dtype or jnp.asarray(0.0).dtype)
    half = jnp.asarray(_GENERALIZATION_HALF_SPANS, grid.dtype)
    values = [2.0 * half[i] * grid - half[i] for i in range(4)]  # (5,) per variable
    x, x_dot, theta, theta_dot = (a.ravel() for a in jnp.meshgrid(*values, indexing="ij"))
    zeros = jnp.zeros_like(x)
    return jnp.stack([x, x_dot, theta, theta_dot, zeros, zeros], axis=-1)

"""experiments.envs.double_pole against an independent plain-Python RK4 of Wieland's equations, the
Euler-Lagrange equations of the frictionless cart (by autodiff of its Lagrangian), the single-pole limit,
conservation laws, symmetry and the failure bounds."""

import math
import random

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from experiments.envs import double_pole as dp

P = dp.DoublePoleParams()
FRICTIONLESS = dp.DoublePoleParams(hinge_friction=0.0, cart_friction=0.0)


# ---- an independent reference: plain floats, Wieland's equations written out for two poles -------------

def reference_derivative(p, s, force):
    x, x_dot, t1, t1_dot, t2, t2_dot = s
    terms = []
    for theta, theta_dot, m, l in ((t1, t1_dot, p.mass_1, p.half_length_1), (t2, t2_dot, p.mass_2, p.half_length_2)):
        hinge = p.hinge_friction * theta_dot / (m * l)
        f_eff = m * l * theta_dot ** 2 * math.sin(theta) + 0.75 * m * math.cos(theta) * (hinge - p.gravity * math.sin(theta))
        m_eff = m * (1 - 0.75 * math.cos(theta) ** 2)
        terms.append((hinge, f_eff, m_eff))
    sgn = 1.0 if x_dot >= 0 else -1.0
    x_acc = (force - p.cart_friction * sgn + terms[0][1] + terms[1][1]) / (p.cart_mass + terms[0][2] + terms[1][2])
    acc = [-0.75 * (x_acc * math.cos(theta) - p.gravity * math.sin(theta) + hinge) / l
           for (hinge, _, _), theta, l in zip(terms, (t1, t2), (p.half_length_1, p.half_length_2))]
    return [x_dot, x_acc, t1_dot, acc[0], t2_dot, acc[1]]


def reference_decision(p, s, action):
    force = max(-1.0, min(1.0, action)) * p.force_magnitude
    h = p.dt
    for _ in range(p.substeps):
        k1 = reference_derivative(p, s, force)
        k2 = reference_derivative(p, [a + 0.5 * h * b for a, b in zip(s, k1)], force)
        k3 = reference_derivative(p, [a + 0.5 * h * b for a, b in zip(s, k2)], force)
        k4 = reference_derivative(p, [a + h * b for a, b in zip(s, k3)], force)
        s = [a + h / 6 * (b1 + 2 * b2 + 2 * b3 + b4) for a, b1, b2, b3, b4 in zip(s, k1, k2, k3, k4)]
    return s


LQR_GAINS = [0.2512, 0.5748, 13.49, 3.485, -8.258, -0.6938]  # a discrete LQR gain of the linearised cart


def reference_trajectory(p, s, steps, seed):
    """A long trajectory near upright: a noisy linear feedback (plain floats) keeps the poles up, so the
    states visited are the ones a controller sees; returns the states, the actions and the noise."""
    rng = random.Random(seed)
    states, actions, noise = [s], [], []
    for _ in range(steps):
        noise.append(rng.uniform(-0.3, 0.3))
        actions.append(-sum(k * v for k, v in zip(LQR_GAINS, s)) + noise[-1])
        s = reference_decision(p, s, actions[-1])
        states.append(s)
    return np.array(states), np.array(actions), np.array(noise)


@pytest.mark.parametrize("params", [P, dp.DoublePoleParams(cart_friction=dp.ESP_CART_FRICTION)],
                         ids=["neat", "esp-friction"])
def test_decision_matches_plain_python_rk4_along_a_long_trajectory(params):
    states, actions, _ = reference_trajectory(params, [0.0, 0.0, 0.07, 0.0, 0.0, 0.0], 3000, seed=1)
    assert np.abs(states[:, 2]).max() < params.failure_angle  # the reference stayed up (no blow-up)
    assert np.abs(states[:, 5]).max() > 0.5  # and moved: the short pole swings at rad/s rates
    one_step = jax.jit(jax.vmap(lambda q, a: dp.decision_step(params, q, a)))
    got = np.asarray(one_step(jnp.asarray(states[:-1], jnp.float32), jnp.asarray(actions, jnp.float32)))
    # float32: each decision is ~16 derivative evaluations of O(1) terms; rounding of ~1e-7 relative on the
    # state and on accelerations up to ~100 rad/s^2 (short pole) over 0.02 s: 1e-5 absolute is ~10x margin.
    np.testing.assert_allclose(got, states[1:], rtol=1e-5, atol=1e-5)


def test_closed_loop_trajectory_matches_plain_python_rk4_in_float64():
    states, _, noise = reference_trajectory(P, [0.1, -0.2, 0.05, 0.1, -0.02, 0.3], 2000, seed=2)
    with jax.enable_x64(True):
        gains = jnp.asarray(LQR_GAINS)

        def body(q, disturbance):  # the same feedback and disturbances, so differences are damped
            q = dp.decision_step(P, q, -gains @ q + disturbance)
            return q, q
        _, got = jax.jit(lambda q, d: jax.lax.scan(body, q, d))(jnp.asarray(states[0]), jnp.asarray(noise))
        got = np.asarray(got)
    assert got.dtype == np.float64
    # 2,000 decisions (40 s): float64 rounding (1e-16 relative) amplified by the unstable modes only between
    # corrections of the stabilising feedback; 1e-9 leaves orders of magnitude of margin.
    np.testing.assert_allclose(got, states[1:], rtol=0, atol=1e-9)


def lagrangian_accelerations(p, q):
    """Frictionless cart with two uniform rods, from L = T - V by autodiff (float64): M(q) qdd = rhs."""
    def lagrangian(pos, vel):
        x, t1, t2 = pos
        xd, t1d, t2d = vel
        T = 0.5 * p.cart_mass * xd ** 2
        V = 0.0
        for th, thd, m, l in ((t1, t1d, p.mass_1, p.half_length_1), (t2, t2d, p.mass_2, p.half_length_2)):
            # centre of mass at (x + l sin th, l cos th); rod inertia about its centre m (2l)^2 / 12
            T += 0.5 * m * ((xd + l * thd * jnp.cos(th)) ** 2 + (l * thd * jnp.sin(th)) ** 2)
            T += 0.5 * (m * (2 * l) ** 2 / 12) * thd ** 2
            V += m * p.gravity * l * jnp.cos(th)
        return T - V

    pos, vel = q[::2], q[1::2]
    mass = jax.hessian(lagrangian, argnums=1)(pos, vel)
    mixed = jax.jacfwd(jax.grad(lagrangian, argnums=1), argnums=0)(pos, vel)
    rhs = jax.grad(lagrangian, argnums=0)(pos, vel) - mixed @ vel
    return jnp.linalg.solve(mass, rhs)  # (x_ddot, theta1_ddot, theta2_ddot) with zero force


def test_frictionless_equations_are_euler_lagrange_of_two_rods_on_a_cart():
    rng = np.random.default_rng(0)
    with jax.enable_x64(True):
        for _ in range(20):
            q = jnp.asarray(rng.uniform([-2, -2, -0.6, -3, -0.6, -10], [2, 2, 0.6, 3, 0.6, 10]))
            got = jnp.stack(dp.accelerations(FRICTIONLESS, q, 0.0))
            np.testing.assert_allclose(got, lagrangian_accelerations(FRICTIONLESS, q), rtol=1e-10, atol=1e-10)


def test_single_pole_limit_is_the_classic_cart_pole():
    """A massless, frictionless short pole leaves the cart and long pole of Barto, Sutton & Anderson (1983)."""
    p = dp.DoublePoleParams(mass_2=1e-12, hinge_friction=0.0)
    rng = np.random.default_rng(1)
    with jax.enable_x64(True):
        for _ in range(20):
            q = rng.uniform([-2, -2, -0.6, -3, -0.6, -3], [2, 2, 0.6, 3, 0.6, 3])
            force = rng.uniform(-10, 10)
            x_ddot, theta_ddot, _ = dp.accelerations(p, jnp.asarray(q), force)
            m, l, M, g, th, thd = p.mass_1, p.half_length_1, p.cart_mass, p.gravity, q[2], q[3]
            temp = (force + m * l * thd ** 2 * math.sin(th)) / (M + m)
            th_acc = (g * math.sin(th) - math.cos(th) * temp) / (l * (4 / 3 - m * math.cos(th) ** 2 / (M + m)))
            x_acc = temp - m * l * th_acc * math.cos(th) / (M + m)
            # the short pole's 1e-12 kg changes the cart's effective mass by about that relative amount
            np.testing.assert_allclose([float(x_ddot), float(theta_ddot)], [x_acc, th_acc], rtol=1e-9, atol=1e-9)


def energy_and_momentum(p, q):
    x, xd, t1, t1d, t2, t2d = q
    energy = 0.5 * p.cart_mass * xd ** 2
    momentum = p.cart_mass * xd
    for th, thd, m, l in ((t1, t1d, p.mass_1, p.half_length_1), (t2, t2d, p.mass_2, p.half_length_2)):
        energy += 0.5 * m * xd ** 2 + m * xd * l * thd * np.cos(th) + 2 / 3 * m * l ** 2 * thd ** 2
        energy += m * p.gravity * l * np.cos(th)
        momentum += m * xd + m * l * thd * np.cos(th)
    return energy, momentum


def rollout(p, q, actions):
    def body(q, a):
        q = dp.decision_step(p, q, a)
        return q, q
    return jax.lax.scan(body, jnp.asarray(q), jnp.asarray(actions, jnp.asarray(q).dtype))[1]


def test_without_friction_or_force_energy_and_momentum_are_conserved():
    q0 = np.array([0.0, 0.3, 0.07, -0.2, -0.05, 1.0])
    with jax.enable_x64(True):
        track = np.asarray(rollout(FRICTIONLESS, q0, np.zeros(100)))  # 2 s: the poles fall well past 36 deg
    assert np.abs(track[:, 2]).max() > 1.0
    e0, p0 = energy_and_momentum(FRICTIONLESS, q0)
    for q in track:
        e, m = energy_and_momentum(FRICTIONLESS, q)
        # Both are invariants of the equations (x is cyclic); RK4 at h = 0.01 s keeps them only up to its
        # truncation error, with the short pole at up to ~25 rad/s: measured 1e-7 J and 1.5e-7 kg m/s.
        assert abs(e - e0) < 1e-6
        assert abs(m - p0) < 1e-6


def test_friction_dissipates_energy():
    q0 = np.array([0.0, 0.0, 0.07, 0.0, 0.0, 0.0])
    p = dp.DoublePoleParams(hinge_friction=1e-3, cart_friction=0.0)
    with jax.enable_x64(True):
        track = np.asarray(rollout(p, q0, np.zeros(30)))
    energies = [energy_and_momentum(p, q)[0] for q in [q0, *track]]
    assert all(b < a for a, b in zip(energies, energies[1:]))


def test_mirrored_states_and_forces_give_mirrored_trajectories():
    rng = np.random.default_rng(2)
    q0 = rng.uniform(-0.1, 0.1, 6)
    actions = rng.uniform(-1, 1, 200)
    for params in (P, dp.DoublePoleParams(cart_friction=dp.ESP_CART_FRICTION)):
        a = np.asarray(rollout(params, jnp.asarray(q0, jnp.float32), actions))
        b = np.asarray(rollout(params, jnp.asarray(-q0, jnp.float32), -actions))
        # sin is odd and cos even in float32 too; the scan amplifies rounding differences of the fused
        # kernels at the unstable modes' rate (~12/s for the short pole) over 4 s: 1e-3 relative to O(1)
        # states is generous, a sign error would be O(1)
        np.testing.assert_allclose(a, -b, rtol=1e-3, atol=1e-3)
    upright = np.asarray(rollout(P, jnp.zeros(6), np.zeros(100)))
    np.testing.assert_array_equal(upright, 0.0)  # the upright rest state is an equilibrium


def test_force_is_clipped_to_ten_newtons():
    q = jnp.asarray([0.0, 0.0, 0.07, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(dp.decision_step(P, q, 5.0), dp.decision_step(P, q, 1.0))
    np.testing.assert_array_equal(dp.decision_step(P, q, -3.0), dp.decision_step(P, q, -1.0))
    x_ddot, _, _ = dp.accelerations(P, jnp.zeros(6), 10.0)
    np.testing.assert_allclose(x_ddot, 10.0 / (1.0 + 0.1 / 4 + 0.01 / 4), rtol=1e-6)  # m (1 - 3/4) at upright


@pytest.mark.parametrize("index, bound", [(0, 2.4), (2, math.radians(36)), (4, math.radians(36))])
def test_failure_bounds_are_strict_and_symmetric(index, bound):
    with jax.enable_x64(True):
        for value, failed in ((bound, False), (-bound, False), (bound * (1 + 1e-12), True),
                              (-bound * (1 + 1e-12), True), (0.99 * bound, False)):
            q = np.zeros(6)
            q[index] = value
            assert bool(dp.out_of_bounds(P, jnp.asarray(q))) is failed
            q[index + 1] = 100.0  # velocities never fail an episode
            assert bool(dp.out_of_bounds(P, jnp.asarray(q))) is failed


def test_non_finite_states_fail():
    for index in range(6):
        for value in (np.nan, np.inf):
            q = np.zeros(6)
            q[index] = value
            assert bool(dp.out_of_bounds(P, jnp.asarray(q)))
    _, state = dp.reset(None, P)
    assert bool(dp.step(None, state, jnp.nan, P)[4]["failed"])  # a NaN network output ends the episode


def test_reset_and_step_api():
    obs, state = dp.reset(jax.random.PRNGKey(0), P)
    np.testing.assert_array_equal(obs, np.float32([0.0, 0.0, 0.07, 0.0, 0.0, 0.0]))
    assert int(state.time) == 0
    step = jax.jit(dp.step)
    obs, state, reward, done, info = step(jax.random.PRNGKey(1), state, 0.0, P)
    # jitted step against the eager decision: different programs, float32 rounding (1 ulp seen)
    np.testing.assert_allclose(obs, dp.decision_step(P, dp.reset(None, P)[0], 0.0), rtol=1e-6, atol=1e-9)
    assert int(state.time) == 1 and float(reward) == 1.0 and not bool(done) and not bool(info["failed"])
    np.testing.assert_allclose(info["damping_term"], np.abs(np.asarray(obs)[:4]).sum(), rtol=1e-6)
    # pushing one way without pause: the long pole falls past 36 deg and that decision earns nothing
    for t in range(2, 200):
        obs, state, reward, done, info = step(None, state, 1.0, P)
        if bool(done):
            break
    assert bool(info["failed"]) and float(reward) == 0.0 and int(state.time) == t
    assert abs(float(obs[2])) > P.failure_angle or abs(float(obs[4])) > P.failure_angle or abs(float(obs[0])) > 2.4
    short = dp.DoublePoleParams(max_steps=3)
    _, state = dp.reset(None, short)
    dones = [bool(step(None, state._replace(time=jnp.int32(t)), 0.0, short)[3]) for t in range(3)]
    assert dones == [False, False, True]  # success ends an episode at max_steps decisions


def test_network_inputs_scaling():
    q = jnp.asarray([[1.2, -1.0, 0.26, 1.0, -0.13, 4.0]])
    np.testing.assert_allclose(dp.network_inputs(q, True), [[0.25, -0.5, 0.5, 0.5, -0.25, 2.0]], rtol=1e-6)
    np.testing.assert_allclose(dp.network_inputs(q, False), [[0.25, 0.5, -0.25]], rtol=1e-6)


def test_generalization_start_states_grid():
    states = np.asarray(dp.generalization_start_states())
    assert states.shape == (625, 6)
    assert len({tuple(s) for s in states}) == 625
    np.testing.assert_array_equal(states[:, 4:], 0.0)
    grid = np.array(dp.GENERALIZATION_GRID)
    for i, half in enumerate((2.16, 1.35, math.radians(3.6), math.radians(8.6))):
        np.testing.assert_allclose(np.unique(states[:, i]), grid * 2 * half - half, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(states[1] - states[0], [0, 0, 0, 0.2 * 2 * math.radians(8.6), 0, 0], atol=1e-6)


def test_bad_state_shape_is_an_error():
    with pytest.raises(ValueError, match="q must have"):
        dp.initial_state(P, jnp.zeros(5))
    with pytest.raises(ValueError, match="last axis of 6"):
        dp.decision_step(P, jnp.zeros((3, 4)), 0.0)

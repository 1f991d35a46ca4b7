"""jaxarm.dynamics: rigid-body terms against autodiff, energy conservation, integrator accuracy, the
co-contraction stability of the chosen operating point, finiteness under any excitation, and the API's
behaviour under jit / vmap / grad and with bad input."""

import dataclasses
import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import jaxarm as ja


pytestmark = pytest.mark.usefixtures("float64_enabled")


def rom_grid(p, n, fraction=1.0):
    lo, hi = (np.asarray(b) for b in ja.posture_bounds(p, fraction))
    return jnp.asarray(list(itertools.product(*[np.linspace(lo[k], hi[k], n) for k in range(3)])))


def strongly_typed(function):
    """`function` jitted, with weakly typed array arguments (e.g. jnp.full(9, 0.5)) made strong first: jit
    compiles separately for weak and strong types, and these tests should compile each function once."""
    compiled = jax.jit(function)

    def call(*args):
        return compiled(*jax.tree.map(lambda x: jnp.asarray(x, jnp.asarray(x).dtype), args))

    call.compiled = compiled
    return call


# Compiled once per module and shape: params are traced arguments, so every parameter set reuses them, and
# every test below uses these few functions at these shapes (20 control steps, 27 or 8 arms).
rollout = strongly_typed(ja.rollout)
control_step = strongly_typed(ja.control_step)
state_derivatives = strongly_typed(jax.vmap(ja.state_derivative, in_axes=(None, 0, None)))
HELD_STEPS = 20


@strongly_typed
def integrate(p, state, excitation, dt, n):
    """n physics steps of dt s with `excitation` held (n is traced: one compilation per integrator)."""
    return jax.lax.fori_loop(0, n, lambda _, current: ja.step(p, current, excitation, dt), state)


@strongly_typed
def held_rollouts(p, states, activation):
    """vmap(rollout): 20 control steps of each state (batched ArmState), every excitation at `activation`."""
    return jax.vmap(lambda s: ja.rollout(p, s, jnp.full((HELD_STEPS, 9), activation, p.dtype)))(states)


def settle(p, thetas, activation, seconds=6):
    """Tracks (fields (N, 20 * seconds, ...)) from rest at each posture (27, 3) with every activation and
    excitation held at `activation`."""
    state = ja.ArmState(thetas, jnp.zeros_like(thetas), jnp.full((thetas.shape[0], 9), activation))
    pieces = []
    for _ in range(seconds):
        track = held_rollouts(p, state, activation)
        pieces.append(track)
        state = jax.tree.map(lambda x: x[:, -1], track)
    return jax.tree.map(lambda *x: jnp.concatenate(x, axis=1), *pieces)


def linearisation(p, theta, activation, h=1e-6):
    """d(theta', omega')/d(theta, omega) (6, 6) at rest at theta with activations frozen at `activation`, by
    central differences in float64 (compiling an exact Jacobian of a step costs far more than this)."""
    offsets = np.concatenate([np.eye(6), -np.eye(6)]) * h
    states = ja.ArmState(theta + offsets[:, :3], jnp.asarray(offsets[:, 3:]), jnp.full((12, 9), activation))
    rates = state_derivatives(p, states, jnp.full(9, activation))
    rates = np.concatenate([np.asarray(rates.theta), np.asarray(rates.omega)], axis=1)
    return ((rates[:6] - rates[6:]) / (2 * h)).T


def linearised_eigenvalues(p, theta, activation):
    """Eigenvalues (1/s) of the linearised dynamics at rest at theta."""
    return np.linalg.eigvals(np.asarray(linearisation(p, theta, activation)))


def equilibrium_of(p, activation):
    """The posture that held co-contraction settles to from 27 starts across the workspace."""
    return jnp.mean(settle(p, rom_grid(p, 3, fraction=0.9), activation).theta[:, -1], axis=0)


def kinetic_energy(p, theta, omega):
    return 0.5 * omega @ ja.mass_matrix(p, theta) @ omega


# ---------------------------------------------------------------- rigid-body terms


def test_mass_matrix_is_symmetric_positive_definite_and_equals_its_autodiff_form(p64):
    """M = sum_k m_k J_k^T J_k + I_k j_k^T j_k with J_k the Jacobian of link k's centre of mass."""
    def centres_of_mass(theta):
        joints = ja.joint_positions(p64, theta)
        direction = (joints[1:] - joints[:3]) / p64.link_lengths_m[:, None]
        return joints[:3] + p64.com_distances_m[:, None] * direction

    angular = jnp.tril(jnp.ones((3, 3)))  # link k turns with joints 1..k

    def autodiff_form(theta):
        jacobians = jax.jacfwd(centres_of_mass)(theta)  # (3 links, 2, 3 joints)
        return sum(p64.link_masses_kg[k] * jacobians[k].T @ jacobians[k]
                   + p64.link_inertias_kgm2[k] * jnp.outer(angular[k], angular[k]) for k in range(3))

    grid = rom_grid(p64, 4)
    mass = np.asarray(jax.jit(jax.vmap(lambda t: ja.mass_matrix(p64, t)))(grid))
    np.testing.assert_allclose(mass, jax.jit(jax.vmap(autodiff_form))(grid), rtol=0, atol=1e-15)
    np.testing.assert_array_equal(mass, np.swapaxes(mass, 1, 2))
    assert np.linalg.eigvalsh(mass).min() > 1e-4


def test_mass_matrix_at_the_reference_posture_matches_the_spec(p64):
    spec = [[0.320, 0.083, 0.002], [0.083, 0.074, 0.008], [0.002, 0.008, 0.0030]]
    np.testing.assert_allclose(ja.mass_matrix(p64, p64.reference_posture_rad), spec, atol=6e-4)


def test_coriolis_equals_the_christoffel_form_from_autodiff(p64):
    """h = (dM/dtheta . omega) omega - 1/2 grad_theta(omega^T M omega)."""
    def christoffel_form(theta, omega):
        dmass = jax.jacfwd(lambda t: ja.mass_matrix(p64, t))(theta)  # (3, 3, 3), last axis d/dtheta
        return (jnp.einsum("ijk,k,j->i", dmass, omega, omega)
                - 0.5 * jnp.einsum("jki,j,k->i", dmass, omega, omega))

    thetas, omegas = rom_grid(p64, 3), jax.random.normal(jax.random.PRNGKey(1), (27, 3)) * 3.0
    closed_form = jax.jit(jax.vmap(lambda t, w: ja.coriolis(p64, t, w)))(thetas, omegas)
    assert np.abs(np.asarray(closed_form)).max() > 0.01
    np.testing.assert_allclose(closed_form, jax.jit(jax.vmap(christoffel_form))(thetas, omegas), rtol=0,
                               atol=1e-13)


def test_free_undamped_arm_conserves_kinetic_energy(p64):
    free = dataclasses.replace(
        ja.default_params(jnp.float64, integrator="rk4"), max_isometric_force_n=jnp.zeros(9),
        joint_damping_nms_per_rad=jnp.zeros(3), joint_lower_rad=jnp.full(3, -100.0),
        joint_upper_rad=jnp.full(3, 100.0))
    state = ja.ArmState(jnp.array([0.3, 1.2, 0.7]), jnp.array([2.0, -3.0, 5.0]), jnp.zeros(9))
    initial = kinetic_energy(free, state.theta, state.omega)
    for _ in range(4):  # 4 x 50 ms at 0.1 ms
        state = integrate(free, state, jnp.zeros(9), 1e-4, 500)
        assert float(kinetic_energy(free, state.theta, state.omega)) == pytest.approx(float(initial), rel=1e-11)
    assert np.abs(np.asarray(state.theta - jnp.array([0.3, 1.2, 0.7]))).max() > 0.5  # it really moved


def stop_torque_reference(p, theta, omega):
    """Plain-Python soft stops, joint by joint: past a limit by d, moving into it at v, the outward push is
    max(0, K spring(d) + C ramp(d) v) with spring C^1 (d^2 / 2w, then d - w / 2) and ramp = min(d / w, 1)."""
    width = float(p.stop_transition_rad)
    torques = []
    for k in range(3):
        lower, upper = float(p.joint_lower_rad[k]), float(p.joint_upper_rad[k])
        stiffness, damping = float(p.stop_stiffness_nm_per_rad[k]), float(p.stop_damping_nms_per_rad[k])
        torque = 0.0
        for depth, outward in ((lower - float(theta[k]), 1.0), (float(theta[k]) - upper, -1.0)):
            if depth > 0:
                spring = depth * depth / (2 * width) if depth < width else depth - width / 2
                inward_speed = -outward * float(omega[k])
                push = stiffness * spring + damping * min(depth / width, 1.0) * inward_speed
                torque += outward * max(push, 0.0)
        torques.append(torque - float(p.joint_damping_nms_per_rad[k]) * float(omega[k]))
    return np.array(torques)


def test_joint_torques_are_muscle_torques_plus_damping_and_stops(p64):
    # shoulder 5 deg below its lower stop, elbow 5 deg above its upper stop, wrist inside
    theta, omega = jnp.radians(jnp.array([5.0, 155.0, 60.0])), jnp.array([1.0, -2.0, 0.5])
    state = ja.ArmState(theta, omega, jnp.linspace(0.0, 1.0, 9))
    muscle = ja.moment_arms(p64, theta).T @ ja.muscle_forces(p64, state)
    other = ja.joint_damping_and_limit_torques(p64, theta, omega)
    np.testing.assert_allclose(ja.joint_torques(p64, state), muscle + other, rtol=1e-13)
    np.testing.assert_allclose(other, stop_torque_reference(p64, theta, omega), rtol=1e-12)
    assert float(other[0]) > 100.0 and float(other[1]) < -100.0  # both push back into the range


def test_soft_stops_are_zero_inside_the_range_continuous_and_never_pull(p64):
    lower, upper = np.asarray(p64.joint_lower_rad), np.asarray(p64.joint_upper_rad)
    width = float(p64.stop_transition_rad)
    torques = jax.jit(jax.vmap(lambda t, w: ja.joint_damping_and_limit_torques(p64, t, w)))
    rng = np.random.default_rng(0)
    omegas = rng.uniform(-30.0, 30.0, (200, 3))
    # inside the range, the limits included: only the joint damping, exactly
    inside = lower + rng.uniform(size=(200, 3)) * (upper - lower)
    inside[:3] = lower, upper, np.where([True, False, True], lower, upper)
    np.testing.assert_array_equal(torques(jnp.asarray(inside), jnp.asarray(omegas)),
                                  -np.asarray(p64.joint_damping_nms_per_rad) * omegas)
    # past the stops, against the plain-Python reference, on both sides of the transition width
    depths = rng.uniform(0.0, 4.0 * width, (200, 3))
    past = np.where(rng.uniform(size=(200, 3)) < 0.5, lower - depths, upper + depths)
    got = np.asarray(torques(jnp.asarray(past), jnp.asarray(omegas)))
    expected = np.stack([stop_torque_reference(p64, t, w) for t, w in zip(past, omegas)])
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12)
    # a stop pushes back into the range or not at all, even while the joint leaves it fast
    stop_part = got + np.asarray(p64.joint_damping_nms_per_rad) * omegas
    assert np.all(np.where(past < lower, stop_part >= 0.0, stop_part <= 0.0))
    assert np.any(np.abs(stop_part) == 0.0) and np.abs(stop_part).max() > 100.0
    # the spring is C^1: its torque and slope are continuous at the limit and at the transition width
    def at_rest(depth):  # the shoulder's lower stop
        return ja.joint_damping_and_limit_torques(p64, lower - jnp.array([depth, 0.0, 0.0]), jnp.zeros(3))[0]

    slope = lambda depth: float(jax.grad(at_rest)(depth))  # noqa: E731
    stiffness = float(p64.stop_stiffness_nm_per_rad[0])
    assert float(at_rest(1e-9)) == pytest.approx(0.0, abs=1e-9) and slope(1e-9) == pytest.approx(0.0, abs=1e-3)
    assert slope(width * (1 - 1e-9)) == pytest.approx(stiffness, rel=1e-6)
    assert slope(width * (1 + 1e-9)) == pytest.approx(stiffness, rel=1e-12)


def test_each_stop_is_inside_the_stability_bound_of_an_explicit_1_ms_step(p64):
    """`step` takes the stops implicitly; a user's explicit step of `state_derivative` must stay stable too. A
    stop on the smallest effective inertia of its joint, I = 1 / (M^-1)_jj over the range of motion, is a
    damped oscillator x'' = -(K / I) x - (C / I) x'; explicit semi-implicit Euler is stable for it iff
    (omega_n dt)^2 + 2 (C / I) dt < 4 (trace and determinant of its 2 x 2 step map)."""
    mass = np.asarray(jax.jit(jax.vmap(lambda t: ja.mass_matrix(p64, t)))(rom_grid(p64, 9)))
    inertia = (1.0 / np.diagonal(np.linalg.inv(mass), axis1=1, axis2=2)).min(axis=0)
    np.testing.assert_allclose(inertia, [0.110, 0.0130, 0.00157], rtol=0.01)  # as documented in params
    dt = float(p64.physics_dt_s)
    natural = np.sqrt(np.asarray(p64.stop_stiffness_nm_per_rad) / inertia) * dt
    decay = np.asarray(p64.stop_damping_nms_per_rad) / inertia * dt
    for n, d in zip(natural, decay):  # the bound, checked on the step map itself
        step_map = np.array([[1 - n * n, dt * (1 - d)], [-n * n / dt, 1 - d]])
        assert np.abs(np.linalg.eigvals(step_map)).max() < 1.0
    assert np.all(natural ** 2 + 2 * decay < 3.2)  # at least 20 % inside the bound


def test_joint_acceleration_solves_the_equations_of_motion(p64):
    theta, omega, torque = jnp.array([0.9, 1.4, 0.6]), jnp.array([1.0, -2.0, 3.0]), jnp.array([3.0, -1.0, 0.4])
    acceleration = ja.joint_acceleration(p64, theta, omega, torque)
    residual = ja.mass_matrix(p64, theta) @ acceleration + ja.coriolis(p64, theta, omega) - torque
    np.testing.assert_allclose(residual, 0.0, atol=1e-12)
    state = ja.ArmState(theta, omega, jnp.full(9, 0.3))
    rate = ja.state_derivative(p64, state, jnp.full(9, 0.7))
    np.testing.assert_allclose(rate.omega, ja.joint_acceleration(p64, theta, omega, ja.joint_torques(p64, state)),
                               rtol=1e-13)
    np.testing.assert_array_equal(rate.theta, omega)
    np.testing.assert_allclose(rate.activation, ja.activation_rate(p64, state.activation, jnp.full(9, 0.7)))


# ---------------------------------------------------------------- activation dynamics


def test_activation_rises_faster_than_it_falls_with_the_published_time_constants(p64):
    def time_to(target, start, excitation):
        a, t = jnp.full(9, start), 0.0
        while abs(float(a[0]) - start) < abs(target - start):
            a = a + 1e-4 * ja.activation_rate(p64, a, jnp.full(9, excitation))
            t += 1e-4
        return t

    rise = time_to(0.632, 0.0, 1.0)
    fall = time_to(1.0 - 0.632, 1.0, 0.0)
    # tau_act (0.5 + 1.5 a) grows from 5 to 20 ms while rising; tau_deact / (0.5 + 1.5 a) from 20 to 80 ms
    assert 0.005 < rise < 0.020 and 0.020 < fall < 0.080 and fall > 2 * rise


# ---------------------------------------------------------------- rest and the operating point


def test_no_passive_drift_at_rest_with_zero_excitation(p64):
    track = rollout(p64, ja.rest_state(p64), jnp.zeros((20, 9)))  # 1 s
    np.testing.assert_array_equal(track.theta[-1], p64.reference_posture_rad)
    np.testing.assert_array_equal(track.omega[-1], np.zeros(3))


def test_constant_co_contraction_holds_the_arm_in_one_stable_interior_equilibrium(p64):
    """From rest anywhere in the workspace, every muscle at a (0.1, 0.2, 0.3) brings the arm to the same
    posture, strictly inside the range of motion, and the linearised dynamics there are stable."""
    starts = rom_grid(p64, 3, fraction=0.9)
    lower, upper = np.asarray(p64.joint_lower_rad), np.asarray(p64.joint_upper_rad)
    for activation in (0.1, 0.2, 0.3):
        tracks = settle(p64, starts, activation)
        final = np.asarray(tracks.theta[:, -1])
        assert np.abs(np.asarray(tracks.omega[:, -1])).max() < 0.1
        assert np.degrees(final.max(axis=0) - final.min(axis=0)).max() < 2.0
        assert np.all(final > lower + np.radians(5.0)) and np.all(final < upper - np.radians(5.0))
        # the way there may graze the stops, but never far
        assert np.all(np.asarray(tracks.theta) > lower - np.radians(3.0))
        assert np.all(np.asarray(tracks.theta) < upper + np.radians(5.0))
        eigenvalues = linearised_eigenvalues(p64, jnp.asarray(final.mean(axis=0)), activation)
        assert eigenvalues.real.max() < -0.5


def test_with_fibres_at_optimal_length_co_contraction_drifts_into_the_stops(p64):
    """The specification's warning, reproduced: the test above fails at l_norm = 1 at the reference."""
    optimal = ja.default_params(jnp.float64, reference_fiber_length=1.0)
    assert linearised_eigenvalues(optimal, optimal.reference_posture_rad, 0.2).real.max() > 1.0
    tracks = settle(optimal, rom_grid(optimal, 3, fraction=0.9), 0.2)
    final = np.asarray(tracks.theta[:, -1])
    at_a_stop = (final > np.asarray(optimal.joint_upper_rad) - 0.01) | (final < np.asarray(optimal.joint_lower_rad)
                                                                      + 0.01)
    assert at_a_stop.any(axis=1).mean() > 0.5


def test_a_perturbation_of_the_co_contraction_equilibrium_decays(p64):
    equilibrium = equilibrium_of(p64, 0.2)
    kicks = equilibrium + jnp.radians(3.0) * jnp.asarray(list(itertools.product([-1.0, 0.0, 1.0], repeat=3)))
    tracks = settle(p64, kicks, 0.2, seconds=3).theta
    offsets = np.degrees(np.abs(np.asarray(tracks - equilibrium)).max(axis=2))
    assert offsets[:, 0].max() > 1.0 and offsets[:, -1].max() < 0.05


def test_single_muscles_can_drive_each_joint_to_both_ends_of_its_range(p64):
    """The ascending-limb operating point still leaves the muscles strong enough to cross the range."""
    groups = {(0, 1): [0], (0, -1): [1], (1, 1): [2], (1, -1): [3], (2, 1): [6], (2, -1): [7]}
    lower, upper = np.asarray(p64.joint_lower_rad), np.asarray(p64.joint_upper_rad)
    for (joint, direction), muscles in groups.items():
        excitation = jnp.zeros(9).at[jnp.asarray(muscles)].set(1.0)
        theta = np.asarray(rollout(p64, ja.rest_state(p64), jnp.tile(excitation, (20, 1))).theta[:, joint])
        if direction > 0:
            assert theta.max() > upper[joint] - np.radians(5.0)
        else:
            assert theta.min() < lower[joint] + np.radians(5.0)


# ---------------------------------------------------------------- integration


def test_integrators_converge_to_a_fine_rk4_reference(p64):
    """200 ms of one muscle at full excitation from rest (the wrist flexor hits its stop), sampled every 50 ms:
    semi-implicit Euler is first order (halving dt halves the error), RK4 at its default 2 ms is within 0.1 deg
    of RK4 at 0.1 ms."""
    rk4 = ja.default_params(jnp.float64, integrator="rk4")
    for muscle in (6, 2):
        excitation = jnp.zeros(9).at[muscle].set(1.0)
        runs = {"reference": (rk4, 1e-4), "rk4": (rk4, 2e-3), "euler": (p64, 1e-3), "euler_half": (p64, 5e-4)}
        states = {name: ja.rest_state(p64) for name in runs}
        errors = {name: 0.0 for name in runs}
        for _ in range(4):
            for name, (p, dt) in runs.items():
                states[name] = integrate(p, states[name], excitation, dt, round(0.05 / dt))
            for name in runs:
                gap = np.degrees(np.abs(np.asarray(states[name].theta - states["reference"].theta)).max())
                errors[name] = max(errors[name], gap)
        moved = np.asarray(states["reference"].theta - p64.reference_posture_rad)
        assert np.degrees(np.abs(moved).max()) > 45.0
        assert errors["euler"] < 4.0 and 1.6 < errors["euler"] / errors["euler_half"] < 2.4
        assert errors["rk4"] < 0.1


def test_float32_follows_float64(p64):
    excitations = jax.random.uniform(jax.random.PRNGKey(4), (20, 9)) * 0.3
    track64 = rollout(p64, ja.rest_state(p64), excitations)
    p32 = ja.default_params(jnp.float32)
    track32 = rollout(p32, ja.rest_state(p32), excitations.astype(jnp.float32))
    assert track32.theta.dtype == jnp.float32 and track32.activation.dtype == jnp.float32
    assert np.abs(np.asarray(track64.theta[-1] - track64.theta[0])).max() > 0.1
    np.testing.assert_allclose(np.asarray(track32.theta, np.float64), track64.theta, atol=1e-3)


@jax.jit
def final_states(p, thetas, omegas, excitations):
    def one(theta, omega, excitation):
        return ja.rollout(p, ja.ArmState(theta, omega, jnp.zeros(9, p.dtype)),
                          jnp.tile(excitation, (40, 1)))  # 2 s
    return jax.vmap(one)(thetas, omegas, excitations)


def assert_finite_and_inside(p, tracks, overshoot_deg=15.0):
    for field in tracks:
        assert np.all(np.isfinite(np.asarray(field)))
    margin = np.radians(overshoot_deg)
    assert np.all(np.asarray(tracks.theta) > np.asarray(p.joint_lower_rad) - margin)
    assert np.all(np.asarray(tracks.theta) < np.asarray(p.joint_upper_rad) + margin)
    assert np.all((np.asarray(tracks.activation) >= 0) & (np.asarray(tracks.activation) <= 1))


FUZZ_BATCH = 8  # arms per call of final_states in the fuzz test, so it compiles once
HELD_SECONDS = 2.0


@jax.jit
def stop_excursions(p, thetas, excitations):
    """From rest at each posture (N, 3) with each excitation (N, 9) held for 2 s: the deepest penetration of
    each joint past either of its stops (N, 3) in rad, checked after every physics step (an impact lasts a few
    steps, shorter than a control step), the largest joint speed (N,) in rad/s, and whether every state stayed
    finite (N,)."""
    lower, upper = p.joint_lower_rad, p.joint_upper_rad
    steps = round(HELD_SECONDS / {"semi_implicit_euler": 1e-3, "rk4": 2e-3}[p.integrator])

    def one(theta, excitation):
        def physics_step(carry, _):
            state, depth, speed, finite = carry
            state = ja.step(p, state, excitation)
            depth = jnp.maximum(depth, jnp.maximum(lower - state.theta, state.theta - upper))
            finite = finite & jnp.all(jnp.isfinite(state.theta)) & jnp.all(jnp.isfinite(state.omega))
            return (state, depth, jnp.maximum(speed, jnp.max(jnp.abs(state.omega))), finite), None

        start = (ja.rest_state(p, theta), jnp.zeros(3, p.dtype), jnp.zeros((), p.dtype), jnp.array(True))
        return jax.lax.scan(physics_step, start, None, length=steps)[0][1:]

    return jax.vmap(one)(thetas, excitations)


def stop_cases(p, n_random):
    """Every corner of the excitation cube from every corner of the range of motion (4,096 arms), then
    n_random uniform postures with uniform excitations and n_random with half the excitations all-or-nothing."""
    lower, upper = np.asarray(p.joint_lower_rad, np.float64), np.asarray(p.joint_upper_rad, np.float64)
    rom_corners = np.array(list(itertools.product(*zip(lower, upper))))
    cube = np.array(list(itertools.product([0.0, 1.0], repeat=9)))
    rng = np.random.default_rng(13)
    postures = lower + rng.uniform(size=(2 * n_random, 3)) * (upper - lower)
    excitations = rng.uniform(size=(2 * n_random, 9))
    binary = rng.uniform(size=(n_random, 9)) < 0.5
    excitations[n_random:][binary] = np.round(rng.uniform(size=binary.sum()))
    thetas = np.concatenate([np.repeat(rom_corners, len(cube), axis=0), postures])
    return (jnp.asarray(thetas, p.dtype),
            jnp.asarray(np.concatenate([np.tile(cube, (len(rom_corners), 1)), excitations]), p.dtype))


# Largest excursion past a stop (deg) allowed per joint. The hand, whipped when the elbow stops, reaches its
# stops at up to ~110 rad/s, i.e. ~6 deg per 1 ms step: only a step that takes the stops at its end holds it.
STOP_EXCURSION_BOUNDS_DEG = (5.0, 5.0, 5.0)


def test_no_joint_passes_a_stop_by_more_than_its_bound_under_any_held_excitation():
    """Constant excitations in [0, 1]^9 drive the arm at up to ~27 (shoulder), ~50 (elbow) and ~110 rad/s
    (wrist) into its stops; no joint goes more than 5 deg past a limit. One jitted vmap over 4,608 arms in
    float32 at the default 1 ms semi-implicit Euler step."""
    p32 = ja.default_params(jnp.float32)
    depth, speed, finite = (np.asarray(x) for x in stop_excursions(p32, *stop_cases(p32, 256)))
    assert finite.all() and speed.max() < 400.0
    assert np.all(np.degrees(depth.max(axis=0)) < STOP_EXCURSION_BOUNDS_DEG)
    assert np.degrees(depth.max(axis=0)).min() > 0.5  # every joint really hits its stops


def test_stops_hold_in_float64_and_stay_stable_with_rk4_at_2_ms(float64_enabled):
    """Every 9th of the 4,096 cube-corner cases (456 arms): float64 at 1 ms within the same bounds; RK4 at 2 ms
    finite and bounded (a 2 ms step moves the whipped wrist ~14 deg, so RK4's excursions are checked against
    the fuzz test's 15 deg)."""
    rk4 = ja.default_params(jnp.float32, integrator="rk4")
    for p, bounds_deg in ((ja.default_params(jnp.float64), STOP_EXCURSION_BOUNDS_DEG), (rk4, (15.0,) * 3)):
        thetas, excitations = stop_cases(p, 0)
        depth, speed, finite = (np.asarray(x) for x in stop_excursions(p, thetas[::9], excitations[::9]))
        assert finite.all() and speed.max() < 400.0
        assert np.all(np.degrees(depth.max(axis=0)) < bounds_deg)


case = st.tuples(st.lists(st.floats(0.0, 1.0), min_size=3, max_size=3),
                 st.lists(st.floats(-4.0, 4.0), min_size=3, max_size=3),
                 st.lists(st.floats(-0.5, 1.5), min_size=9, max_size=9))


@settings(max_examples=20, deadline=None)
@given(st.lists(case, min_size=FUZZ_BATCH, max_size=FUZZ_BATCH))
def test_fuzzed_postures_velocities_and_excitations_stay_finite(cases):
    p32 = ja.default_params(jnp.float32)
    where, omega, excitation = (np.asarray(x, np.float32) for x in zip(*cases))
    lower, upper = np.asarray(p32.joint_lower_rad), np.asarray(p32.joint_upper_rad)
    theta = lower + where * (upper - lower)
    tracks = final_states(p32, jnp.asarray(theta, jnp.float32), jnp.asarray(omega), jnp.asarray(excitation))
    assert_finite_and_inside(p32, tracks)


def test_excitations_outside_the_unit_interval_are_clipped(p64):
    state = ja.ArmState(p64.reference_posture_rad, jnp.zeros(3), jnp.full(9, 0.5))
    excitations = jnp.full((20, 9), 3.0).at[::2].set(-2.0).at[:, 4].set(0.3)
    np.testing.assert_array_equal(rollout(p64, state, excitations).omega,
                                  rollout(p64, state, jnp.clip(excitations, 0.0, 1.0)).omega)
    for outside, inside in ((2.0, 1.0), (-1.0, 0.0)):
        np.testing.assert_array_equal(control_step(p64, state, jnp.full(9, outside)).theta,
                                      control_step(p64, state, jnp.full(9, inside)).theta)
        np.testing.assert_array_equal(integrate(p64, state, jnp.full(9, outside), 1e-3, 1).activation,
                                      integrate(p64, state, jnp.full(9, inside), 1e-3, 1).activation)
        np.testing.assert_array_equal(ja.activation_rate(p64, state.activation, jnp.full(9, outside)),
                                      ja.activation_rate(p64, state.activation, jnp.full(9, inside)))


def test_semi_implicit_euler_step_and_control_step_as_substeps(p64):
    state = ja.ArmState(p64.reference_posture_rad, jnp.array([0.2, -0.1, 0.3]), jnp.full(9, 0.1))
    excitation = jnp.linspace(0.0, 0.5, 9)
    rate = ja.state_derivative(p64, state, excitation)
    for dt in (1e-3, 3e-4):
        new = integrate(p64, state, excitation, dt, 1)
        np.testing.assert_allclose(new.omega, state.omega + dt * rate.omega, rtol=1e-14)
        np.testing.assert_allclose(new.theta, state.theta + dt * new.omega, rtol=1e-14)
        np.testing.assert_allclose(new.activation, state.activation + dt * rate.activation, rtol=1e-14)
    stepped = integrate(p64, state, excitation, 1e-3, p64.substeps)
    for a, b in zip(stepped, control_step(p64, state, excitation)):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-15)


def test_at_a_stop_the_step_takes_the_stops_at_the_end_of_the_step(p64):
    """Past or about to pass a limit, one step solves (M + dt C + dt^2 K) (omega' - omega) / dt = tau_muscle
    - B omega + tau_stop(theta + dt omega, omega) - h, with K and C the stops' slopes there, taken here by
    autodiff of the public continuous-time torques (the shoulder enters its onset region at 9 rad/s, the elbow
    rests 2 deg past its lower limit, the wrist is 0.5 deg from its upper one at 100 rad/s)."""
    lower, upper = np.asarray(p64.joint_lower_rad), np.asarray(p64.joint_upper_rad)
    theta = jnp.array([lower[0] + np.radians(0.5), lower[1] - np.radians(2.0), upper[2] - np.radians(0.5)])
    omega = jnp.array([-9.0, 0.0, 100.0])
    state = ja.ArmState(theta, omega, jnp.full(9, 0.4))
    excitation = jnp.linspace(0.0, 1.0, 9)
    dt = 1e-3
    new = integrate(p64, state, excitation, dt, 1)
    other = ja.joint_damping_and_limit_torques
    predicted = theta + dt * omega
    assert np.all((predicted < lower) | (predicted > upper))  # every joint meets a stop within the step
    muscle = ja.joint_torques(p64, state) - other(p64, theta, omega)
    rhs = muscle + other(p64, predicted, omega) - ja.coriolis(p64, theta, omega)
    stiffness = -jnp.diagonal(jax.jacfwd(other, argnums=1)(p64, predicted, omega))
    damping = -jnp.diagonal(jax.jacfwd(other, argnums=2)(p64, predicted, omega)) - p64.joint_damping_nms_per_rad
    lhs = (ja.mass_matrix(p64, theta) + jnp.diag(dt * damping + dt * dt * stiffness)) @ (new.omega - omega) / dt
    np.testing.assert_allclose(lhs, rhs, rtol=1e-10)
    np.testing.assert_allclose(new.theta, theta + dt * new.omega, rtol=1e-14)
    assert float(new.theta[2] - upper[2]) < 0.5 * dt * float(omega[2])  # the wrist is braked within the step


def test_rollout_returns_the_state_after_each_control_step(p64):
    excitations = jnp.full((20, 9), 0.2).at[5:].set(0.4)
    track = rollout(p64, ja.rest_state(p64), excitations)
    assert track.theta.shape == (20, 3) and track.omega.shape == (20, 3) and track.activation.shape == (20, 9)
    state = ja.rest_state(p64)
    for t in range(3):
        state = control_step(p64, state, excitations[t])
        np.testing.assert_allclose(track.theta[t], state.theta, rtol=1e-14)


def test_rest_state_and_joint_limits(p64):
    rest = ja.rest_state(p64)
    np.testing.assert_array_equal(rest.theta, p64.reference_posture_rad)
    assert not np.any(np.asarray(rest.omega)) and not np.any(np.asarray(rest.activation))
    np.testing.assert_array_equal(ja.rest_state(p64, [0.5, 0.6, 0.7]).theta, [0.5, 0.6, 0.7])
    lower, upper = ja.joint_limits(p64)
    np.testing.assert_allclose(np.degrees(lower), [10.0, 5.0, 5.0])
    np.testing.assert_allclose(np.degrees(upper), [150.0, 150.0, 100.0])


def test_grad_of_a_rollout_matches_finite_differences(p64):
    state = ja.rest_state(p64)

    def hand_distance(excitations):
        final = ja.rollout(p64, state, excitations).theta[-1]
        return jnp.sum(jnp.square(ja.endpoint(p64, final) - jnp.array([-0.2, 0.4])))

    loss_and_gradient = jax.jit(jax.value_and_grad(hand_distance))
    excitations = jnp.full((3, 9), 0.15, jnp.float64)  # strongly typed, as the perturbed ones: one compile
    _, gradient = loss_and_gradient(excitations)
    direction = jax.random.normal(jax.random.PRNGKey(2), excitations.shape)
    h = 1e-6
    numeric = (loss_and_gradient(excitations + h * direction)[0]
               - loss_and_gradient(excitations - h * direction)[0]) / (2 * h)
    assert float(jnp.abs(gradient).max()) > 0
    assert float(jnp.vdot(gradient, direction)) == pytest.approx(float(numeric), rel=1e-5)


def test_every_public_function_works_under_jit_vmap_and_grad(p64):
    """Every public function at a state past two soft stops with stretched muscles: vmapped it equals its
    unbatched value, and its gradient is finite and matches central differences. The scans (control_step,
    rollout) have their own tests: vmap against one rollout per arm, grad against finite differences."""
    outputs = {
        "joint_positions": lambda t, w, a: ja.joint_positions(p64, t),
        "endpoint": lambda t, w, a: ja.endpoint(p64, t),
        "endpoint_jacobian": lambda t, w, a: ja.endpoint_jacobian(p64, t),
        "muscle_lengths": lambda t, w, a: ja.muscle_lengths(p64, t),
        "muscle_attachment_points": lambda t, w, a: ja.muscle_attachment_points(p64, t)[1],
        "moment_arms": lambda t, w, a: ja.moment_arms(p64, t),
        "fiber_state": lambda t, w, a: ja.fiber_state(p64, t, w)[1],
        "muscle_forces": lambda t, w, a: ja.muscle_forces(p64, ja.ArmState(t, w, a)),
        "active_force_gain": lambda t, w, a: ja.active_force_gain(p64, t, w),
        "passive_muscle_force": lambda t, w, a: ja.passive_muscle_force(p64, t),
        "joint_torques": lambda t, w, a: ja.joint_torques(p64, ja.ArmState(t, w, a)),
        "joint_damping_and_limit_torques": lambda t, w, a: ja.joint_damping_and_limit_torques(p64, t, w),
        "mass_matrix": lambda t, w, a: ja.mass_matrix(p64, t),
        "coriolis": lambda t, w, a: ja.coriolis(p64, t, w),
        "joint_acceleration": lambda t, w, a: ja.joint_acceleration(p64, t, w, jnp.ones(3)),
        "activation_rate": lambda t, w, a: ja.activation_rate(p64, a, jnp.full(9, 0.6)),
        "state_derivative": lambda t, w, a: ja.state_derivative(p64, ja.ArmState(t, w, a), jnp.full(9, 0.6)).omega,
        "step": lambda t, w, a: ja.step(p64, ja.ArmState(t, w, a), jnp.full(9, 0.6)).theta,
        "force_curves": lambda t, w, a: ja.force_length(a) * ja.force_velocity(a - 0.5) + ja.passive_force(a + 1),
    }
    point = (jnp.radians(jnp.array([5.0, 152.0, 60.0])), jnp.array([0.3, -0.2, 0.5]), jnp.linspace(0.1, 0.9, 9))
    directions = tuple(jax.random.normal(key, x.shape)
                       for key, x in zip(jax.random.split(jax.random.PRNGKey(5), 3), point))
    spread = (jnp.linspace(-0.3, 0.3, 8)[:, None], jnp.linspace(-1.0, 1.0, 8)[:, None], 0.0)
    batch = tuple(x + s * jnp.ones((8,) + x.shape) for x, s in zip(point, spread))
    item = tuple(x[3] for x in batch)
    h = 1e-6

    def check(function):
        """Batched value at item 3, the value alone, the gradient's directional derivative and the two
        perturbed totals: one jitted program per function (op-by-op eager grads dispatch thousands of ops)."""
        total = lambda t, w, a: jnp.sum(function(t, w, a))  # noqa: E731
        gradient = jax.grad(total, argnums=(0, 1, 2))(*point)
        return (jax.vmap(function)(*batch)[3], function(*item), gradient,
                sum(jnp.vdot(g, d) for g, d in zip(gradient, directions)),
                total(*(x + h * d for x, d in zip(point, directions))),
                total(*(x - h * d for x, d in zip(point, directions))))

    for name, function in outputs.items():
        batched, alone, gradient, directional, plus, minus = jax.jit(check, static_argnums=0)(function)
        np.testing.assert_allclose(batched, alone, rtol=1e-12, atol=1e-15, err_msg=name)
        assert all(np.all(np.isfinite(np.asarray(g))) for g in gradient), name
        assert float(directional) == pytest.approx(float(plus - minus) / (2 * h), rel=1e-5, abs=1e-6), name
    assert float(jnp.abs(outputs["passive_muscle_force"](*point)).max()) > 0
    assert float(jnp.abs(outputs["joint_damping_and_limit_torques"](*point)).max()) > 1.0


def test_vmap_of_rollout_equals_one_rollout_per_arm(p64):
    thetas = rom_grid(p64, 3, fraction=0.5)
    states = ja.ArmState(thetas, jnp.zeros_like(thetas), jnp.full((27, 9), 0.2))
    batched = held_rollouts(p64, states, 0.25)
    for k in (0, 13, 26):
        single = rollout(p64, jax.tree.map(lambda x: x[k], states), jnp.full((20, 9), 0.25))
        for a, b in zip(single, jax.tree.map(lambda x: x[k], batched)):
            np.testing.assert_allclose(a, b, rtol=1e-11, atol=1e-13)


def test_outputs_keep_the_params_dtype_even_with_x64_enabled():
    p32 = ja.default_params(jnp.float32)
    state = ja.rest_state(p32)
    outputs = [ja.joint_positions(p32, state.theta), ja.endpoint_jacobian(p32, state.theta),
               ja.moment_arms(p32, state.theta), *ja.fiber_state(p32, state.theta, state.omega),
               ja.muscle_forces(p32, state), ja.passive_muscle_force(p32, state.theta),
               ja.joint_torques(p32, state), ja.mass_matrix(p32, state.theta),
               ja.coriolis(p32, state.theta, state.omega),
               ja.activation_rate(p32, state.activation, jnp.ones(9)), *rollout(p32, state, jnp.ones((20, 9)))]
    assert {str(x.dtype) for x in outputs} == {"float32"}


def test_rollout_compiles_once_per_shape(p64):
    rollout(p64, ja.rest_state(p64), jnp.zeros((20, 9)))
    compiled = rollout.compiled._cache_size()
    for seed in range(3):
        other = ja.default_params(jnp.float64, reference_fiber_length=0.85 + 0.05 * seed)
        rollout(other, ja.rest_state(other, jnp.full(3, 0.5 + seed)), jnp.full((20, 9), 0.1 * seed))
    assert rollout.compiled._cache_size() == compiled


def test_bad_shapes_raise_naming_the_argument(p64):
    rest = ja.rest_state(p64)
    with pytest.raises(ValueError, match=r"excitation must have shape \(9,\), got \(3,\)"):
        ja.step(p64, rest, jnp.zeros(3))
    with pytest.raises(ValueError, match=r"state.theta must have shape \(3,\), got \(4,\)"):
        ja.control_step(p64, rest._replace(theta=jnp.zeros(4)), jnp.zeros(9))
    with pytest.raises(ValueError, match=r"state.activation must have shape \(9,\)"):
        ja.joint_torques(p64, rest._replace(activation=jnp.zeros((1, 9))))
    with pytest.raises(ValueError, match=r"excitations must have shape \(T, 9\) with T >= 1, got \(9,\)"):
        ja.rollout(p64, rest, jnp.zeros(9))
    with pytest.raises(ValueError, match=r"excitations must have shape \(T, 9\)"):
        ja.rollout(p64, rest, jnp.zeros((5, 8)))
    with pytest.raises(ValueError, match=r"torque must have shape \(3,\)"):
        ja.joint_acceleration(p64, rest.theta, rest.omega, jnp.zeros(9))
    with pytest.raises(ValueError, match=r"theta must have shape \(3,\)"):
        ja.mass_matrix(p64, jnp.zeros((3, 3)))
    with pytest.raises(ValueError, match=r"state.omega must have shape \(3,\), got \(2,\)"):
        jax.jit(lambda s: ja.step(p64, s, jnp.zeros(9)))(rest._replace(omega=jnp.zeros(2)))

"""The classical reference controller (experiments.reference): DLS step, static optimisation, PD stage,
and the full controller reaching targets."""

import math

import jax
import jax.numpy as jnp
import numpy as np

import jaxarm
from experiments import control, reach_metrics, reference

P = jaxarm.default_params()


def test_dls_step_matches_the_formula_and_the_step_limit():
    rng = np.random.default_rng(0)
    lower, upper = (np.asarray(b) for b in jaxarm.posture_bounds(P, 0.7))
    thetas = rng.uniform(lower, upper, (20, 3)).astype(np.float32)
    offsets = rng.normal(0.0, 1.0, (20, 2)) * np.where(np.arange(20) < 10, 0.002, 0.2)[:, None]
    hands = np.stack([np.asarray(jaxarm.endpoint(P, q)) for q in thetas])
    targets = (hands + offsets).astype(np.float32)
    steps = np.asarray(jax.vmap(lambda q, t: reference.dls_step(P, q, t))(thetas, targets))
    for q, t, hand, step in zip(thetas, targets, hands, steps):
        jac = np.asarray(jaxarm.endpoint_jacobian(P, q), np.float64)
        exact = jac.T @ np.linalg.solve(jac @ jac.T + 0.02 ** 2 * np.eye(2), (t - hand).astype(np.float64))
        exact *= min(1.0, math.radians(5.0) / np.abs(exact).max())
        np.testing.assert_allclose(step, exact, rtol=2e-3, atol=1e-6)
    assert np.abs(steps).max() <= math.radians(5.0) * (1 + 1e-6)
    # far targets saturate the limit, near ones (2 mm) do not
    assert np.allclose(np.abs(steps[10:]).max(axis=1), math.radians(5.0), rtol=1e-5)
    assert np.all(np.abs(steps[:10]).max(axis=1) < math.radians(5.0))


def kkt_violation(matrix, torque, lower, upper, regularisation, a):
    """Largest violation of the optimality conditions of the box-constrained least squares."""
    scale = np.abs(matrix).sum(axis=1)
    m, b = matrix / scale[:, None], torque / scale
    gradient = m.T @ (m @ a - b) + regularisation * a
    inside = (a > lower + 1e-5) & (a < upper - 1e-5)
    at_lower, at_upper = a <= lower + 1e-5, a >= upper - 1e-5
    return max(np.abs(gradient[inside]).max(initial=0.0), (-gradient[at_lower]).max(initial=0.0),
               gradient[at_upper].max(initial=0.0))


def test_static_optimisation_satisfies_the_optimality_conditions():
    rng = np.random.default_rng(1)
    matrices = rng.normal(0.0, 1.0, (6, 3, 9)).astype(np.float32)
    torques = (rng.normal(0.0, 1.0, (6, 3)) * np.array([0.2, 1.0, 30.0, 0.2, 1.0, 30.0])[:, None]).astype(np.float32)
    solve = jax.jit(jax.vmap(lambda m, t: reference.static_optimisation(m, t, 0.05, 1.0, 1e-3, 3000)))
    solutions = np.asarray(solve(matrices, torques))
    assert np.all(solutions >= 0.05 - 1e-6) and np.all(solutions <= 1.0 + 1e-6)
    for m, t, a in zip(matrices, torques, solutions):
        assert kkt_violation(m.astype(np.float64), t, 0.05, 1.0, 1e-3, a.astype(np.float64)) < 1e-4
    # large torques push some activations to the upper bound: the bound is active, not violated
    assert np.any(solutions[2] > 1.0 - 1e-5)


def test_classical_activation_produces_the_desired_torque():
    theta = P.reference_posture_rad + jnp.asarray([0.1, -0.2, 0.1], P.dtype)
    omega = jnp.asarray([0.3, -0.2, 0.5], P.dtype)
    dtheta = jnp.asarray([0.02, -0.03, 0.04], P.dtype)
    gains = reference.DEFAULT_GAINS
    excitation = reference.classical_activation(P, theta, omega, dtheta, gains, iterations=2000)
    matrix, tau_0 = reference.muscle_torque_model(P, theta, omega)
    wanted = reference.desired_torque(P, theta, omega, dtheta, gains.kp_per_s2, gains.kd_per_s)
    produced = matrix @ excitation + tau_0
    np.testing.assert_allclose(produced, wanted, rtol=0.02, atol=0.02)
    # the model is the arm's: the torque at activation = excitation is what jaxarm computes
    state = jaxarm.ArmState(theta, omega, excitation)
    np.testing.assert_allclose(jaxarm.joint_torques(P, state), produced, rtol=1e-4, atol=1e-4)


def test_reference_controller_reaches_and_holds_targets():
    targets = reach_metrics.held_out_targets(P, 4, seed=3)
    pa, aa = reference.reference_controller(P)
    traj = control.run_reaches(P, pa, aa, jaxarm.rest_state(P), targets, steps=30, epsilon_m=0.0)
    metrics = reach_metrics.reach_metrics(traj, targets)
    assert metrics["summary"]["success_rate"] == 1.0
    assert metrics["summary"]["median_error_m"] < 1e-3
    assert np.all(np.asarray(traj.dtheta) <= math.radians(5.0) + 1e-6)

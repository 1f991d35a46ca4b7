"""NEAT fitness functions (experiments.tasks) against plain NumPy evaluations of known networks."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxarm
from experiments import control, features, reference, tasks
from jaxneat.activations import activation_index
from jaxneat.genome import minimal_population
from jaxneat.network import compile_networks, with_parameters

P = jaxarm.default_params()


def linear_population(weights, activation="identity"):
    """Minimal genomes (inputs + bias -> outputs), weights (P, I + 1, O): row I is the bias node."""
    size, n_src, n_out = weights.shape
    pop = minimal_population(size, n_src - 1, n_out, True, 64, 256)
    pop.conn_weight[:, :n_src * n_out] = weights.reshape(size, -1)  # innovation order: (in, out) row-major
    pop.node_activation[:, n_src:n_src + n_out] = activation_index(activation)
    return compile_networks(pop)


def test_regression_fitness_matches_numpy():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(50, 3)).astype(np.float32)
    y = rng.normal(size=(50, 2)).astype(np.float32)
    w = rng.uniform(0.0, 2.0, 50).astype(np.float32)
    weights = rng.normal(size=(4, 4, 2)).astype(np.float32)
    weights[0] = 0.0
    weights[0, 3] = (w[:, None] * y).sum(0) / w.sum()  # genome 0 predicts the weighted mean: fitness 0.5
    result = tasks.regression_fitness(linear_population(weights), x, y, weights=w, chunk_size=16)
    prediction = np.einsum("si,pio->pso", np.c_[x, np.ones(50)], weights)
    wmse = (w[None, :, None] * (prediction - y) ** 2).sum((1, 2)) / (w.sum() * 2)
    mean = (w[:, None] * y).sum(0) / w.sum()
    reference_mse = (w[:, None] * (y - mean) ** 2).sum() / (w.sum() * 2)
    np.testing.assert_allclose(result.components["wmse"], wmse, rtol=1e-4)
    np.testing.assert_allclose(result.fitness, 1 / (1 + np.sqrt(wmse / reference_mse)), rtol=1e-4)
    assert result.fitness[0] == pytest.approx(0.5, abs=1e-4)
    assert np.all((result.fitness > 0) & (result.fitness <= 1))
    with pytest.raises(ValueError, match="weights"):
        tasks.regression_fitness(linear_population(weights), x, y, weights=-w)


def test_regression_task_uses_the_feature_scaling():
    from experiments.datasets import Dataset

    rng = np.random.default_rng(1)
    theta = rng.uniform(0.5, 1.5, (6, 3))
    rel = rng.normal(0.0, 0.02, (6, 2))
    meta = {"kind": "position_angle_paper", "input_blocks": ["theta", "target_rel"], "output_block": "dtheta",
            "num_samples": 6}
    d = Dataset(np.c_[theta, rel].astype(np.float32), rng.normal(0.0, 0.03, (6, 3)).astype(np.float32), meta)
    f = features.PositionAngleFeatures.for_arm(P, target_scale_m=0.05)
    task = tasks.RegressionTask(d, f)
    x, y = f.training_arrays(d)
    np.testing.assert_allclose(y, d.targets / np.radians(5.0), rtol=1e-6)
    lower, upper = np.asarray(P.joint_lower_rad), np.asarray(P.joint_upper_rad)
    np.testing.assert_allclose(x[:, :3], 2 * (theta - lower) / (upper - lower) - 1, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(x[:, 3:], rel / np.maximum(np.linalg.norm(rel, axis=1, keepdims=True), 0.05),
                               rtol=1e-5)
    fitness = task(linear_population(np.zeros((2, 6, 3), np.float32)))
    np.testing.assert_allclose(task.components["wmse"], np.mean(y ** 2), rtol=1e-4)
    assert fitness.shape == (2,)


def closed_loop_case(weights):
    """(features, nets, targets, task): linear relu Angle-Activation genomes of `weights` (P, 4, 9) on dtheta,
    with the DLS stage, from rest at the reference posture to 5 cm right of and above the hand, 4 steps."""
    f = features.AngleActivationFeatures.for_arm(P, inputs=("dtheta",), excitation_scale=0.1)
    nets = linear_population(weights, "relu")
    hand = np.asarray(jaxarm.endpoint(P, P.reference_posture_rad))
    targets = jnp.asarray(hand + np.array([[0.05, 0.0], [0.0, 0.05]]), P.dtype)
    task = tasks.ClosedLoopTask(P, reference.dls_policy(P), f, jaxarm.rest_state(P), targets, steps=4,
                                hold_steps=2, tolerance_m=0.01, cap_m=0.1)
    return f, nets, targets, task


def test_closed_loop_fitness_matches_the_loop_and_the_formula():
    weights = np.zeros((3, 4, 9), np.float32)
    weights[1, 3] = 0.5  # constant excitation 0.05 on every muscle (bias node weight)
    weights[2, 0, 0] = 1.0  # shoulder flexor driven by the commanded shoulder rotation
    f, nets, targets, task = closed_loop_case(weights)
    fitness = task(nets)
    # genome 0 never excites a muscle: the arm stays at rest, 5 cm from both targets
    assert fitness[0] == pytest.approx(1 / (1 + 5.0), rel=1e-4)
    # the other genomes: the formula on the population's own trajectories
    traj = control.run_reaches_population(P, reference.dls_policy(P), control.network_policy(nets, f, P),
                                          jaxarm.rest_state(P), targets, steps=4)
    last = np.minimum(np.asarray(traj.error_m[-2:]), 0.1)
    np.testing.assert_allclose(fitness, 1 / (1 + last.mean(axis=(0, 2)) / 0.01), rtol=1e-5)
    assert fitness[1] != fitness[2] and fitness[1] != fitness[0]
    assert task.components["held_fraction"].shape == (3,) and task.components["nonfinite"].sum() == 0


def test_closed_loop_refinement_loss_is_the_fitness_cost_and_has_the_finite_difference_gradient():
    # three genomes, as in the test above, so that task(nets) is the program it compiled; genome 0 is checked
    weights = np.zeros((3, 4, 9), np.float32)
    weights[0, 3] = 0.3  # constant excitation 0.03 on every muscle
    weights[0, 0, 0] = 1.0  # shoulder flexor driven by the commanded shoulder rotation
    _, nets, _, task = closed_loop_case(weights)
    refinement = task.refinement()
    # one compiled program for the loss and its gradient (the finite differences use its loss)
    loss_and_gradient = jax.jit(jax.value_and_grad(
        lambda w: refinement.loss_fn(with_parameters(nets, conn_weight=w), refinement.data)[0]))
    loss = lambda w: float(loss_and_gradient(w)[0])  # noqa: E731
    value, gradient = loss_and_gradient(nets.conn_weight)
    assert 1 / (1 + float(value)) == pytest.approx(task(nets)[0], rel=1e-5)
    gradient = np.asarray(gradient)[0]
    # float32 central differences: the loss (about 4) is resolved to ~5e-7, so a step of 1e-2 leaves ~1e-4 of
    # rounding in each difference quotient; the loss is smooth in these weights (no cap or stop radius reached)
    step = 1e-2
    for slot in (0, 27, 28, 31):  # dtheta_0 -> muscle 0, bias -> muscles 0, 1 and 4
        shift = np.zeros(nets.conn_weight.shape, np.float32)
        shift[0, slot] = step
        quotient = (loss(nets.conn_weight + shift) - loss(nets.conn_weight - shift)) / (2 * step)
        assert gradient[slot] == pytest.approx(quotient, rel=0.02, abs=2e-3), slot
    assert np.abs(gradient[[27, 28, 31]]).min() > 0.01  # the excitations move the hand: a gradient to check


def test_closed_loop_task_from_a_reach_dataset():
    from experiments import datasets

    d = datasets.closed_loop_reaches(P, n_long=1, n_short=2, seed=3)
    f = features.AngleActivationFeatures.for_arm(P, inputs=("dtheta",))
    task = tasks.ClosedLoopTask.from_dataset(P, reference.dls_policy(P), f, d, steps=4, hold_steps=2)
    np.testing.assert_array_equal(np.asarray(task.start_state.theta), d.inputs[:, :3])
    np.testing.assert_array_equal(np.asarray(task.start_state.omega), d.inputs[:, 3:])
    np.testing.assert_array_equal(np.asarray(task.start_state.activation), 0.0)
    np.testing.assert_array_equal(np.asarray(task.targets), d.targets)
    with pytest.raises(ValueError, match="closed_loop_reaches"):
        tasks.ClosedLoopTask.from_dataset(P, reference.dls_policy(P), f, datasets.Dataset(
            d.inputs, d.targets, dict(d.meta, kind="position_activation")))


def test_near_target_weights():
    from experiments.datasets import Dataset

    rel = np.array([[0.001, 0.0], [0.0, 0.02], [-0.006, 0.006], [0.3, 0.1]], np.float32)
    meta = {"kind": "position_angle_paper", "input_blocks": ["theta", "target_rel"], "output_block": "dtheta",
            "num_samples": 4}
    d = Dataset(np.c_[np.zeros((4, 3), np.float32), rel], np.zeros((4, 3), np.float32), meta)
    np.testing.assert_array_equal(tasks.near_target_weights(d, radius_m=0.01, boost=4.0), [5.0, 1.0, 5.0, 1.0])

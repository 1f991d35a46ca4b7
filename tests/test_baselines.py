"""experiments.baselines: optax-trained MLPs (loss goes down, early stopping keeps the best validation step,
vmapped seeds equal single runs, the fitness formula equals NEAT's regression fitness)."""

import jax
import numpy as np
import pytest

from experiments import baselines
from experiments.tasks import regression_fitness
from jaxneat import NEAT, NEATConfig, forward_population


def _tiny(n=40, seed=0):
    rng = np.random.default_rng(seed)
    x = rng.uniform(-1, 1, (n, 2)).astype(np.float32)
    y = np.stack([np.sin(2 * x[:, 0]) * x[:, 1], x[:, 0] - x[:, 1] ** 2], 1).astype(np.float32)
    return x, y


TRAINING = baselines.MLPTraining(hidden=(8,), learning_rate=0.02, max_steps=300, patience=300)


def test_training_reduces_the_loss_and_keeps_the_best_validation_step():
    x, y = _tiny()
    result, _ = baselines.fit_seeds([0, 1, 2], np.stack([x] * 3), np.stack([y] * 3), TRAINING)
    curve = np.asarray(result.loss_curve)
    assert np.all(curve[:, -1] < 0.2 * curve[:, 0])
    assert np.all(np.asarray(result.train_loss) < 0.2 * curve[:, 0])
    single = baselines.train_mlp(jax.random.PRNGKey(1), *_split(x, y, 1), TRAINING)
    np.testing.assert_allclose(single.validation_loss, result.validation_loss[1], rtol=1e-5)
    train, val = baselines.split_indices(np.random.default_rng(1), len(x), 0.2)
    kept = baselines.seed_params(result.params, 1)
    val_loss = baselines.weighted_mse(baselines.mlp_apply(kept, x[val]), y[val], np.ones(len(val), np.float32))
    np.testing.assert_allclose(val_loss, result.validation_loss[1], rtol=1e-5)


def _split(x, y, seed):
    train, val = baselines.split_indices(np.random.default_rng(seed), len(x), 0.2)
    ones = lambda rows: np.ones(len(rows), np.float32)
    return x[train], y[train], ones(train), x[val], y[val], ones(val)


def test_early_stopping_stops_updates_after_patience():
    x, y = _tiny(12)
    training = baselines.MLPTraining(hidden=(32, 32), learning_rate=0.05, max_steps=400, patience=20)
    result = baselines.train_mlp(jax.random.PRNGKey(0), *_split(x, y, 0), training)
    assert int(result.steps_run) == int(result.best_step) + 20 < 400
    curve, steps = np.asarray(result.loss_curve), int(result.steps_run)
    assert np.all(np.isfinite(curve[:steps])) and np.all(np.isnan(curve[steps:]))


def test_prediction_fitness_is_the_neat_regression_fitness():
    x, y = _tiny(30)
    neat = NEAT(NEATConfig.preset("paper", num_inputs=2, num_outputs=2, pop_size=6))
    nets = neat.networks(neat.init(0))
    prediction = np.asarray(forward_population(nets, x))
    weights = np.random.default_rng(0).uniform(0.5, 2.0, len(x)).astype(np.float32)
    for w in (None, weights):
        np.testing.assert_allclose(baselines.prediction_fitness(prediction, y, w),
                                   regression_fitness(nets, x, y, w).fitness, rtol=1e-5)


def test_sizes_and_bad_settings():
    assert baselines.num_parameters(5, (32, 32), 3) == 6 * 32 + 33 * 32 + 33 * 3
    assert baselines.parse_hidden("16x8") == (16, 8) and baselines.parse_hidden("0") == ()
    with pytest.raises(ValueError, match="hidden"):
        baselines.parse_hidden("16xa")
    with pytest.raises(ValueError, match="patience"):
        baselines.MLPTraining(patience=0)
    with pytest.raises(ValueError, match="at least 2"):
        baselines.split_indices(np.random.default_rng(0), 1, 0.2)

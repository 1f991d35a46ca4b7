"""Fixed-topology baselines: multilayer perceptrons trained with optax (Adam) on the controllers' datasets.

The paper (section III.E) claims that "neural networks with fixed topology structure behave badly when
there is not enough data" while NEAT networks "perform pretty well", without measuring it;
`experiments.claims` measures it with these baselines. An MLP of hidden sizes (h_1, ..., h_k) maps the
network-unit inputs (`experiments.features`) through tanh layers to linear outputs. Training: Adam on the
(weighted) mean squared error, full batch (or random minibatches), with early stopping on a held-out
validation split of the training data: the parameters of the step with the lowest validation loss are
kept, and updates stop once the validation loss has not improved for `patience` steps. Fitness is the
NEAT regression fitness of `experiments.tasks.regression_fitness`, 1 / (1 + sqrt(wmse / reference_mse)),
computed here from predictions (`prediction_fitness`; the tests check it equals the NEAT one).

Pure JAX: `train_mlp` trains one network (one seed, one training split) in a single `lax.scan`, and
`train_mlps` vmaps it over seeds (each seed its own initial weights and training subset of the same size),
so a whole sweep of seeds compiles and runs once per (sizes, data shape).
"""

from __future__ import annotations

import dataclasses
import functools
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax


@dataclasses.dataclass(frozen=True)
class MLPTraining:
    """Static training settings (hashable: part of the compiled code's identity)."""

    hidden: tuple[int, ...] = (32, 32)
    learning_rate: float = 0.01
    max_steps: int = 2000
    patience: int = 200  # steps without a better validation loss before updates stop
    batch_size: int = 0  # 0: full batch

    def __post_init__(self):
        if not all(isinstance(h, int) and h >= 1 for h in self.hidden):
            raise ValueError(f"hidden: layer sizes must be integers >= 1, got {self.hidden}")
        for key in ("max_steps", "patience"):
            if getattr(self, key) < 1:
                raise ValueError(f"{key}: must be >= 1, got {getattr(self, key)}")
        if not self.learning_rate > 0:
            raise ValueError(f"learning_rate: must be > 0, got {self.learning_rate}")
        if self.batch_size < 0:
            raise ValueError(f"batch_size: must be >= 0 (0: full batch), got {self.batch_size}")


def parse_hidden(text: str) -> tuple[int, ...]:
    """Hidden sizes from "32x32" (or "8"; "0" or "" for a linear model)."""
    if text in ("", "0"):
        return ()
    try:
        sizes = tuple(int(part) for part in text.split("x"))
    except ValueError:
        raise ValueError(f"hidden sizes must look like '32x32', got {text!r}") from None
    if not all(s >= 1 for s in sizes):
        raise ValueError(f"hidden sizes must be >= 1, got {text!r}")
    return sizes


def layer_sizes(num_inputs: int, hidden: tuple[int, ...], num_outputs: int) -> tuple[int, ...]:
    return (num_inputs, *hidden, num_outputs)


def num_parameters(num_inputs: int, hidden: tuple[int, ...], num_outputs: int) -> int:
    """Weights and biases of the MLP."""
    sizes = layer_sizes(num_inputs, hidden, num_outputs)
    return sum((a + 1) * b for a, b in zip(sizes[:-1], sizes[1:]))


def init_mlp(key, sizes: tuple[int, ...]):
    """[(W (a, b), bias (b,)), ...]: Glorot-uniform weights, zero biases."""
    params = []
    for k, (a, b) in zip(jax.random.split(key, len(sizes) - 1), zip(sizes[:-1], sizes[1:])):
        limit = jnp.sqrt(6.0 / (a + b))
        params.append((jax.random.uniform(k, (a, b), jnp.float32, -limit, limit), jnp.zeros(b, jnp.float32)))
    return params


def mlp_apply(params, x):
    """x (..., I) -> (..., O): tanh hidden layers, linear output."""
    for w, b in params[:-1]:
        x = jnp.tanh(x @ w + b)
    w, b = params[-1]
    return x @ w + b


def weighted_mse(prediction, targets, weights):
    """sum_s w_s ||prediction_s - y_s||^2 / (O sum_s w_s) (the wmse of `experiments.tasks`)."""
    return jnp.sum(weights[:, None] * jnp.square(prediction - targets)) / (jnp.sum(weights) * targets.shape[-1])


def reference_mse(targets, weights=None) -> float:
    """Weighted variance of the targets about their weighted mean (the fitness's reference)."""
    targets = np.asarray(targets, np.float64)
    weights = np.ones(targets.shape[0]) if weights is None else np.asarray(weights, np.float64)
    mean = (weights[:, None] * targets).sum(0) / weights.sum()
    return float((weights[:, None] * np.square(targets - mean)).sum() / (weights.sum() * targets.shape[1]))


def prediction_fitness(prediction, targets, weights=None, reference=None) -> np.ndarray:
    """The regression fitness 1 / (1 + sqrt(wmse / reference_mse)) of predictions (..., S, O) of targets
    (S, O); non-finite wmse scores 0, as in `experiments.tasks.regression_fitness`."""
    targets = np.asarray(targets, np.float64)
    weights = np.ones(targets.shape[0]) if weights is None else np.asarray(weights, np.float64)
    reference = reference_mse(targets, weights) if reference is None else reference
    if not reference > 0:
        raise ValueError(f"reference_mse must be > 0 (are all targets equal?), got {reference}")
    error = np.square(np.asarray(prediction, np.float64) - targets).sum(-1)
    wmse = (error * weights).sum(-1) / (weights.sum() * targets.shape[1])
    finite = np.isfinite(wmse)
    return np.where(finite, 1.0 / (1.0 + np.sqrt(np.where(finite, wmse, 0.0) / reference)), 0.0)


class TrainResult(NamedTuple):
    params: list  # the kept (best validation) parameters
    train_loss: jax.Array  # loss on the training split at the kept step
    validation_loss: jax.Array  # best validation loss
    best_step: jax.Array  # step of the kept parameters (0: the initial ones)
    steps_run: jax.Array  # steps with updates before early stopping
    loss_curve: jax.Array  # (max_steps,) training-split loss before each step (NaN after stopping)


@functools.partial(jax.jit, static_argnames=("training",))
def train_mlp(key, x_train, y_train, w_train, x_val, y_val, w_val, training: MLPTraining) -> TrainResult:
    """One MLP on one training / validation split (weights w_* (S,); zero-weight samples are padding)."""
    init_key, batch_key = jax.random.split(key)
    params = init_mlp(init_key, layer_sizes(x_train.shape[-1], training.hidden, y_train.shape[-1]))
    optimizer = optax.adam(training.learning_rate)
    loss = lambda q, x, y, w: weighted_mse(mlp_apply(q, x), y, w)
    n = x_train.shape[0]
    batch = training.batch_size if 0 < training.batch_size < n else 0

    def step(carry):
        index, params, opt_state, best, best_val, best_step, since, running, curve = carry
        if batch:
            rows = jax.random.choice(jax.random.fold_in(batch_key, index), n, (batch,), replace=False)
            grads = jax.grad(loss)(params, x_train[rows], y_train[rows], w_train[rows])
            value = loss(params, x_train, y_train, w_train)
        else:
            value, grads = jax.value_and_grad(loss)(params, x_train, y_train, w_train)
        updates, new_opt_state = optimizer.update(grads, opt_state, params)
        params = optax.apply_updates(params, updates)
        val = loss(params, x_val, y_val, w_val)
        better = val < best_val
        best = jax.tree.map(lambda a, b: jnp.where(better, a, b), params, best)
        best_step = jnp.where(better, index + 1, best_step)
        best_val = jnp.where(better, val, best_val)
        since = jnp.where(better, 0, since + 1)
        return (index + 1, params, new_opt_state, best, best_val, best_step, since, since < training.patience,
                curve.at[index].set(value))

    # A while loop, so a batch of seeds (vmapped: until every seed has stopped) does no work after stopping.
    initial_val = loss(params, x_val, y_val, w_val)
    carry = (jnp.int32(0), params, optimizer.init(params), params, initial_val, jnp.int32(0), jnp.int32(0),
             jnp.bool_(True), jnp.full(training.max_steps, jnp.nan, jnp.float32))
    carry = jax.lax.while_loop(lambda c: c[7] & (c[0] < training.max_steps), step, carry)
    steps_run, _, _, best, best_val, best_step, _, _, curve = carry
    return TrainResult(best, loss(best, x_train, y_train, w_train), best_val, best_step, steps_run, curve)


train_mlps = jax.jit(jax.vmap(train_mlp, in_axes=(0, 0, 0, 0, 0, 0, 0, None)), static_argnames=("training",))
train_mlps.__doc__ = "`train_mlp` over a leading seed axis of every argument but `training`."


def split_indices(rng: np.random.Generator, n: int, validation_fraction: float) -> tuple[np.ndarray, np.ndarray]:
    """(training rows, validation rows) of n samples: round(fraction n) validation rows, at least one, and
    at least one training row."""
    if n < 2:
        raise ValueError(f"a train / validation split needs at least 2 samples, got {n}")
    n_val = min(max(1, int(round(validation_fraction * n))), n - 1)
    order = rng.permutation(n)
    return np.sort(order[n_val:]), np.sort(order[:n_val])


def fit_seeds(seeds, x_subsets, y_subsets, training: MLPTraining, validation_fraction: float = 0.2):
    """Train one MLP per seed, seed i on its subset x_subsets[i] (n, I), y_subsets[i] (n, O), split into
    training and validation rows by `split_indices` (seeded by the seed). Returns the vmapped
    `TrainResult` (leading seed axis) and the wall time in s (compilation included)."""
    seeds = [int(s) for s in seeds]
    x_subsets, y_subsets = np.asarray(x_subsets, np.float32), np.asarray(y_subsets, np.float32)
    splits = [split_indices(np.random.default_rng(s), x_subsets.shape[1], validation_fraction) for s in seeds]
    take = lambda a, which: np.stack([a[i][split[which]] for i, split in enumerate(splits)])
    ones = lambda a: np.ones(a.shape[:2], np.float32)
    x_tr, y_tr, x_va, y_va = take(x_subsets, 0), take(y_subsets, 0), take(x_subsets, 1), take(y_subsets, 1)
    keys = jnp.stack([jax.random.PRNGKey(s) for s in seeds])
    start = time.perf_counter()
    result = train_mlps(keys, x_tr, y_tr, ones(x_tr), x_va, y_va, ones(x_va), training)
    jax.block_until_ready(result)
    return result, time.perf_counter() - start


def predict(params, x):
    """Predictions of the MLP(s) `params` (a leading seed axis allowed) on x (S, I)."""
    return jax.vmap(mlp_apply, in_axes=(0, None))(params, x) if params[0][0].ndim == 3 else mlp_apply(params, x)


def seed_params(params, index: int):
    """The parameters of seed `index` from a vmapped result."""
    return jax.tree.map(lambda a: a[index], params)

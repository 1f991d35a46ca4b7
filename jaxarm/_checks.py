"""Trace-time argument checks: shapes are static under `jit`, so these cost nothing in compiled code."""

import jax.numpy as jnp


def as_array(name, value, shape, dtype):
    """`value` as a `dtype` array of exactly `shape`, or a ValueError naming `name` and the expected shape."""
    array = jnp.asarray(value, dtype=dtype)
    if array.shape != tuple(shape):
        raise ValueError(f"{name} must have shape {tuple(shape)}, got {array.shape}")
    return array


def as_matrix_rows(name, value, row_shape, dtype):
    """`value` as a `dtype` array of shape (T, *row_shape) for any T >= 1, or a ValueError naming `name`."""
    array = jnp.asarray(value, dtype=dtype)
    if array.ndim != 1 + len(row_shape) or array.shape[1:] != tuple(row_shape) or array.shape[0] < 1:
        expected = "(T, " + ", ".join(str(n) for n in row_shape) + ") with T >= 1"
        raise ValueError(f"{name} must have shape {expected}, got {array.shape}")
    return array

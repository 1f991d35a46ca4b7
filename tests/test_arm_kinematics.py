"""jaxarm.kinematics against plain trigonometry and autodiff."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxarm as ja


pytestmark = pytest.mark.usefixtures("float64_enabled")


def postures():
    return np.asarray(list(itertools.product(np.linspace(-1.0, 3.5, 4), repeat=3)))


def test_joint_positions_are_the_planar_chain(p64):
    lengths = [0.31, 0.27, 0.15]
    positions = jax.jit(jax.vmap(lambda t: ja.joint_positions(p64, t)))(jnp.asarray(postures()))
    for theta, joints in zip(postures(), np.asarray(positions)):
        phi = np.cumsum(theta)
        expected = np.zeros((4, 2))
        for k in range(3):
            expected[k + 1] = expected[k] + lengths[k] * np.array([np.cos(phi[k]), np.sin(phi[k])])
        np.testing.assert_allclose(joints, expected, atol=1e-15)


def test_endpoint_at_the_reference_posture(p64):
    np.testing.assert_allclose(ja.endpoint(p64, p64.reference_posture_rad), [-0.3298, 0.3226], atol=1e-4)


def test_endpoint_jacobian_equals_autodiff(p64):
    thetas = jnp.asarray(postures())
    closed_form = jax.jit(jax.vmap(lambda t: ja.endpoint_jacobian(p64, t)))(thetas)
    autodiff = jax.jit(jax.vmap(jax.jacfwd(lambda t: ja.endpoint(p64, t))))(thetas)
    np.testing.assert_allclose(closed_form, autodiff, atol=1e-15)


def test_bad_shapes_raise_naming_the_argument(p64):
    with pytest.raises(ValueError, match=r"theta must have shape \(3,\), got \(2, 3\)"):
        ja.endpoint(p64, jnp.zeros((2, 3)))
    with pytest.raises(ValueError, match=r"theta must have shape \(3,\), got \(\)"):
        ja.endpoint_jacobian(p64, 0.5)

"""jaxarm.params: the default arm's numbers follow the derivation rules they document (docs/arm_model.md §4),
and the parameter pytree behaves under jit."""

import dataclasses
import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxarm as ja


pytestmark = pytest.mark.usefixtures("float64_enabled")


def test_peak_isometric_torques_at_the_reference_posture_are_the_targets(p64):
    """a = 1, v = 0 at theta_ref: shoulder 60/45, elbow 60/45, wrist 12/7 N m (flexion/extension)."""
    theta = p64.reference_posture_rad
    torque_per_muscle = ja.moment_arms(p64, theta) * ja.active_force_gain(p64, theta, jnp.zeros(3))[:, None]
    flexion = np.asarray(jnp.sum(jnp.maximum(torque_per_muscle, 0.0), axis=0))
    extension = -np.asarray(jnp.sum(jnp.minimum(torque_per_muscle, 0.0), axis=0))
    np.testing.assert_allclose(flexion, [60.0, 60.0, 12.0], rtol=0.01)
    np.testing.assert_allclose(extension, [45.0, 45.0, 7.0], rtol=0.01)
    # bi-articular shares: muscle 5 30 % of elbow flexion, 6 33 % of elbow extension, 9 35 % of wrist flexion
    shares = np.asarray(torque_per_muscle)
    assert shares[4, 1] / flexion[1] == pytest.approx(0.30, abs=0.01)
    assert -shares[5, 1] / extension[1] == pytest.approx(0.33, abs=0.01)
    assert shares[8, 2] / flexion[2] == pytest.approx(0.35, abs=0.01)


def test_optimal_fibre_lengths_follow_the_excursion_rule(p64):
    """l_opt = largest excursion of l_MT from its reference value over the range of motion / 0.35."""
    lo, hi = np.asarray(p64.joint_lower_rad), np.asarray(p64.joint_upper_rad)
    grid = jnp.asarray(list(itertools.product(*[np.linspace(lo[k], hi[k], 15) for k in range(3)])))
    lengths = np.asarray(jax.jit(jax.vmap(lambda t: ja.muscle_lengths(p64, t)))(grid))
    reference = np.asarray(ja.muscle_lengths(p64, p64.reference_posture_rad))
    excursion = np.maximum(lengths.max(axis=0) - reference, reference - lengths.min(axis=0))
    np.testing.assert_allclose(p64.optimal_fiber_length_m, excursion / 0.35, rtol=0.02)


def test_reference_lengths_match_the_spec_table(p64):
    np.testing.assert_allclose(ja.muscle_lengths(p64, p64.reference_posture_rad),
                               [0.105, 0.114, 0.100, 0.071, 0.325, 0.295, 0.089, 0.182, 0.299], atol=6e-4)


@pytest.mark.parametrize("fibre_length", [0.8, 0.9, 1.0])
def test_operating_point_puts_every_fibre_at_the_requested_length(fibre_length):
    p = ja.default_params(jnp.float64, reference_fiber_length=fibre_length)
    l_norm, _ = ja.fiber_state(p, p.reference_posture_rad, jnp.zeros(3))
    np.testing.assert_allclose(l_norm, fibre_length, atol=1e-14)
    # F_max rescaled with f_L so that the isometric strength at the reference posture does not change
    gain = ja.active_force_gain(p, p.reference_posture_rad, jnp.zeros(3)) / ja.force_velocity(0.0)
    np.testing.assert_allclose(gain, ja.params.FORCES_AT_OPTIMAL_LENGTH_N, rtol=1e-12)


def test_dtypes_and_integrators():
    for dtype in (jnp.float32, jnp.float64):
        p = ja.default_params(dtype)
        assert all(leaf.dtype == dtype for leaf in jax.tree.leaves(p))
    euler, rk4 = ja.default_params(), ja.default_params(integrator="rk4")
    assert (euler.integrator, euler.substeps) == ("semi_implicit_euler", 50)
    assert (rk4.integrator, rk4.substeps) == ("rk4", 25)
    assert float(euler.physics_dt_s) == pytest.approx(1e-3) and float(rk4.physics_dt_s) == pytest.approx(2e-3)
    assert float(euler.control_interval_s) == pytest.approx(0.05)
    assert float(rk4.control_interval_s) == pytest.approx(0.05)


def test_bad_arguments_raise_clear_errors():
    with pytest.raises(ValueError, match="integrator must be one of"):
        ja.default_params(integrator="euler")
    with pytest.raises(ValueError, match="dtype must be float32 or float64"):
        ja.default_params(jnp.int32)
    with pytest.raises(ValueError, match="reference_fiber_length must be in"):
        ja.default_params(reference_fiber_length=2.0)
    with jax.enable_x64(False):
        with pytest.raises(ValueError, match="float64 needs 64-bit JAX"):
            ja.default_params(jnp.float64)


def test_params_are_a_pytree_with_static_structure(p64):
    leaves, treedef = jax.tree.flatten(p64)
    assert len(leaves) == 21 and all(isinstance(leaf, jax.Array) for leaf in leaves)
    rebuilt = jax.tree.unflatten(treedef, leaves)
    assert rebuilt.origin_bodies == p64.origin_bodies and rebuilt.substeps == 50
    doubled = jax.jit(lambda p: jax.tree.map(lambda x: 2 * x, p))(p64)
    np.testing.assert_array_equal(doubled.link_lengths_m, 2 * p64.link_lengths_m)
    assert doubled.integrator == p64.integrator
    batched = jax.vmap(lambda scale: ja.endpoint(
        dataclasses.replace(p64, link_lengths_m=scale * p64.link_lengths_m), p64.reference_posture_rad))(
        jnp.array([1.0, 2.0]))
    np.testing.assert_allclose(batched[1], 2 * batched[0], rtol=1e-14)

"""Network input/output scaling (experiments.features): the link-frame target inputs make the
Jacobian-transpose step linear, the Angle-Activation inputs and the inertial excitation scale, the JSON round
trip."""

import jax.numpy as jnp
import numpy as np
import pytest

import jaxarm
from experiments import control
from test_control import P


def test_link_frame_targets_make_the_jacobian_transpose_step_linear():
    from experiments.features import PositionAngleFeatures

    f = PositionAngleFeatures.for_arm(P, target_transform="linear", target_scale_m=1.0,
                                      target_frames=("base", "upper_arm", "forearm", "hand"))
    rng = np.random.default_rng(0)
    lengths = np.asarray(P.link_lengths_m)
    for _ in range(5):
        theta = rng.uniform(0.3, 1.5, 3).astype(np.float32)
        rel = rng.normal(0.0, 0.05, 2).astype(np.float32)
        x = np.asarray(f.encode_arrays(theta, rel))
        assert x.shape == (f.num_inputs,) == (11,)
        np.testing.assert_allclose(x[3:5], rel, rtol=1e-6)
        frames = x[5:].reshape(3, 2)
        np.testing.assert_allclose(np.linalg.norm(frames, axis=1), np.linalg.norm(rel), rtol=1e-5)
        transpose_step = np.asarray(jaxarm.endpoint_jacobian(P, theta)).T @ rel
        linear = [sum(lengths[k] * frames[k, 1] for k in range(j, 3)) for j in range(3)]
        np.testing.assert_allclose(transpose_step, linear, rtol=1e-4, atol=1e-7)
    np.testing.assert_allclose(f.decode(jnp.asarray([2.0, -0.5, 0.1])), np.radians([5.0, -2.5, 0.5]), rtol=1e-6)


def test_angle_activation_inputs_and_inertial_scale():
    from experiments import features

    scale = features.inertial_excitation_scale(P, 20.0)
    f = features.AngleActivationFeatures.for_arm(P, inputs=("fiber_length_change", "fiber_velocity", "dtheta"),
                                                 excitation_scale=scale)
    assert f.num_inputs == 21 and f.stored_blocks == ("theta", "dtheta", "fiber_velocity")
    theta, dtheta = P.reference_posture_rad, jnp.asarray([0.05, -0.02, 0.03], P.dtype)
    obs = control.observe(P, jaxarm.ArmState(theta, jnp.asarray([0.5, 0.0, -0.5], P.dtype), jnp.zeros(9, P.dtype)),
                          jnp.zeros(2, P.dtype))
    x = np.asarray(f.encode(obs, dtheta, P))
    after, _ = jaxarm.fiber_state(P, theta + dtheta, jnp.zeros(3, P.dtype))
    np.testing.assert_allclose(x[:9] * 0.02, after - obs.fiber_length, rtol=1e-4, atol=1e-7)
    np.testing.assert_allclose(x[9:18] * 0.05, obs.fiber_velocity, rtol=1e-5)
    np.testing.assert_allclose(x[18:], dtheta / np.radians(5.0), rtol=1e-5)
    np.testing.assert_allclose(f.decode(jnp.full(9, 2.0)), np.minimum(2.0 * scale, 1.0), rtol=1e-6)
    # each muscle alone at its scale accelerates its most-accelerated joint by 20 rad/s^2 (from rest)
    for muscle in (0, 6, 8):
        activation = jnp.zeros(9, P.dtype).at[muscle].set(scale[muscle])
        state = jaxarm.ArmState(theta, jnp.zeros(3, P.dtype), activation)
        torque = np.asarray(jaxarm.joint_torques(P, state))
        inertia = np.diag(np.asarray(jaxarm.mass_matrix(P, theta)))
        assert np.max(np.abs(torque) / inertia) == pytest.approx(20.0, rel=1e-3)


def test_features_round_trip_through_json():
    import json

    from experiments import features

    for f in (features.PositionAngleFeatures.for_arm(P, target_frames=("hand", "base")),
              features.AngleActivationFeatures.for_arm(P, inputs=features.PAPER_AA_INPUTS,
                                                       excitation_scale=np.linspace(0.1, 0.5, 9))):
        again = features.from_dict(json.loads(json.dumps(features.to_dict(f))))
        assert again == f and hash(again) == hash(f)
    with pytest.raises(ValueError, match="kind"):
        features.from_dict({"kind": "mlp"})

"""Training sets (experiments.datasets): shapes, ranges, labels against their definitions, determinism,
and the npz + JSON round trip."""

import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxarm
from experiments import datasets, reference
from experiments.features import block_columns

P = jaxarm.default_params()
MAX = np.array([0.22, 0.33, 0.06, 0.07, 0.14, 0.17, 0.04, 0.045, 0.09])  # about the calibrated maxima


def columns(dataset, block):
    return dataset.inputs[:, block_columns(dataset.meta["input_blocks"])[block]]


def test_position_angle_tracks_and_labels():
    d = datasets.position_angle_paper(P, n_targets=3, steps=20, seed=4)
    assert d.inputs.shape == (60, 5) and d.targets.shape == (60, 3) and d.inputs.dtype == np.float32
    theta, rel = columns(d, "theta"), columns(d, "target_rel")
    targets = np.asarray(d.meta["params"]["targets_m"], np.float32)
    np.testing.assert_allclose(theta[::20], np.tile(P.reference_posture_rad, (3, 1)), atol=1e-6)
    hands = np.asarray(jax.jit(jax.vmap(lambda q: jaxarm.endpoint(P, q)))(theta))
    np.testing.assert_allclose(rel, np.repeat(targets, 20, axis=0) - hands, atol=1e-6)
    labels = np.asarray(datasets._dls_steps(P, theta, np.repeat(targets, 20, axis=0), math.radians(5.0), 0.02))
    np.testing.assert_allclose(d.targets, labels, atol=1e-6)
    assert np.abs(d.targets).max() <= math.radians(5.0) + 1e-6
    # consecutive postures differ by at most 5 deg per joint (the applied, noisy step) and tracks converge
    assert np.abs(np.diff(theta.reshape(3, 20, 3), axis=1)).max() <= math.radians(5.0) + 1e-6
    assert np.all(np.linalg.norm(rel.reshape(3, 20, 2)[:, -1], axis=-1) < np.linalg.norm(rel[::20], axis=-1))
    again = datasets.position_angle_paper(P, n_targets=3, steps=20, seed=4)
    np.testing.assert_array_equal(again.inputs, d.inputs)
    assert again.meta == d.meta
    other = datasets.position_angle_paper(P, n_targets=3, steps=20, seed=5)
    assert not np.array_equal(other.inputs, d.inputs)


def test_angle_activation_paper_grid_and_recorded_rotation():
    d = datasets.angle_activation_paper(P, levels=(0.0, 1.0), max_excitation=MAX, seed=2)
    assert d.inputs.shape == (2 ** 9, 21) and d.targets.shape == (2 ** 9, 9)
    assert d.meta["input_blocks"] == ["fiber_length", "fiber_velocity", "dtheta"]
    assert len({tuple(row) for row in np.round(d.targets / MAX).astype(int)}) == 2 ** 9
    # re-simulate one sample from its recorded start: the same rotation
    full = datasets.angle_activation_paper(P, levels=(0.0, 1.0), max_excitation=MAX, seed=2,
                                           input_blocks=("theta", "omega", "activation", "dtheta"))
    i = 37
    start = jaxarm.ArmState(columns(full, "theta")[i], columns(full, "omega")[i], columns(full, "activation")[i])
    after = jaxarm.control_step(P, start, full.targets[i])
    np.testing.assert_allclose(columns(full, "dtheta")[i], after.theta - start.theta, atol=1e-5)
    assert np.all(np.abs(columns(full, "omega")) <= 1.0) and np.all(columns(full, "activation") <= MAX + 1e-7)
    rest = datasets.angle_activation_paper(P, levels=(0.0, 1.0), max_excitation=MAX, states="rest")
    np.testing.assert_array_equal(columns(rest, "fiber_velocity"), 0.0)
    assert full.meta["params"]["max_excitation"] == pytest.approx(MAX.tolist())


def test_calibrated_maximum_rotates_by_five_degrees():
    maxima = datasets.calibrate_max_excitation(P, iterations=20)
    assert np.all((maxima > 0.01) & (maxima < 1.0))
    for muscle in (0, 6):
        excitation = jnp.zeros(9, P.dtype).at[muscle].set(maxima[muscle])
        rotation = jaxarm.control_step(P, jaxarm.rest_state(P), excitation).theta - P.reference_posture_rad
        assert float(jnp.max(jnp.abs(rotation))) == pytest.approx(math.radians(5.0), rel=1e-3)


def test_angle_activation_working_labels_are_the_teacher():
    gains = reference.Gains(200.0, 20.0, 0.0, 1e-3)
    # 4 reaches of 30 steps: the shapes of tests/test_reference.py, so the loop compiles once per session
    d = datasets.angle_activation_working(P, n_random=40, n_loop=120, loop_steps=30, gains=gains, seed=3)
    assert d.inputs.shape == (160, 45) and d.targets.shape == (160, 9)
    assert np.all((d.targets >= 0) & (d.targets <= 1))
    theta, omega, dtheta = columns(d, "theta"), columns(d, "omega"), columns(d, "dtheta")
    for i in (0, 39, 40, 100):
        label = reference.classical_activation(P, theta[i], omega[i], dtheta[i], gains)
        np.testing.assert_allclose(d.targets[i], label, atol=2e-5)
    assert np.abs(dtheta).max() <= math.radians(5.0) + 1e-6
    # fibre state columns are the arm's at the recorded state
    l_norm, v_norm = jaxarm.fiber_state(P, theta[100], omega[100])
    np.testing.assert_allclose(columns(d, "fiber_length")[100], l_norm, atol=1e-6)
    np.testing.assert_allclose(columns(d, "fiber_velocity")[100], v_norm, atol=1e-6)
    # loop states start at rest; the first recorded previous excitation of a reach is zero
    np.testing.assert_array_equal(omega[40], 0.0)
    np.testing.assert_array_equal(columns(d, "previous_excitation")[40], 0.0)
    assert np.any(columns(d, "previous_excitation")[41] > 0)
    assert d.meta["params"]["gains"]["kp_per_s2"] == 200.0 and d.meta["params"]["loop_reaches"] == 4


def test_position_activation_holds_the_posture():
    d = datasets.position_activation(P, n_targets=4, iterations=1500)
    assert d.inputs.shape == (4, 2) and d.targets.shape == (4, 9)
    assert np.all(d.targets >= 0.05 - 1e-6)
    for posture, hand, activation in zip(d.meta["params"]["postures_rad"], d.inputs, d.targets):
        np.testing.assert_allclose(jaxarm.endpoint(P, jnp.asarray(posture, P.dtype)), hand, atol=1e-6)
        torque = jaxarm.joint_torques(P, jaxarm.ArmState(jnp.asarray(posture, P.dtype), jnp.zeros(3, P.dtype),
                                                         jnp.asarray(activation)))
        # the co-contraction torques cancel to well within 1 % of the muscles' active torque
        matrix, _ = reference.muscle_torque_model(P, jnp.asarray(posture, P.dtype), jnp.zeros(3, P.dtype))
        assert np.all(np.abs(torque) < 0.01 * np.abs(np.asarray(matrix)).sum(axis=1) * 0.05 * 9)


def test_save_load_round_trip(tmp_path):
    d = datasets.position_activation(P, n_targets=4, iterations=1500)
    npz, meta = d.save(tmp_path / "sets" / "table1")
    assert npz.name == "table1.npz" and meta.name == "table1.json"
    assert sorted(p.name for p in (tmp_path / "sets").iterdir()) == ["table1.json", "table1.npz"]
    loaded = datasets.Dataset.load(tmp_path / "sets" / "table1.npz")
    np.testing.assert_array_equal(loaded.inputs, d.inputs)
    np.testing.assert_array_equal(loaded.targets, d.targets)
    assert loaded.meta == d.meta == json.loads(meta.read_text())
    with np.load(npz, allow_pickle=False) as data:
        assert sorted(data.files) == ["inputs", "targets"]
    broken = dict(d.meta, num_samples=5)
    (tmp_path / "bad.json").write_text(json.dumps(broken))
    np.savez(tmp_path / "bad.npz", inputs=d.inputs, targets=d.targets)
    with pytest.raises(ValueError, match="shape"):
        datasets.Dataset.load(tmp_path / "bad")


def test_bad_parameters_are_named():
    with pytest.raises(ValueError, match="n_targets"):
        datasets.position_angle_paper(P, n_targets=0)
    with pytest.raises(ValueError, match="states"):
        datasets.angle_activation_paper(P, max_excitation=MAX, states="moving")
    with pytest.raises(ValueError, match="input_blocks"):
        datasets.angle_activation_working(P, n_random=5, n_loop=0, input_blocks=("hand",))
    with pytest.raises(ValueError, match="max_excitation"):
        datasets.angle_activation_paper(P, max_excitation=np.zeros(9))


def test_closed_loop_reaches():
    d = datasets.closed_loop_reaches(P, n_long=3, n_short=4, short_rotation_deg=8.0, short_speed_rad_s=0.5, seed=7)
    assert d.inputs.shape == (7, 6) and d.targets.shape == (7, 2)
    theta, omega = columns(d, "theta"), columns(d, "omega")
    np.testing.assert_allclose(theta[:3], np.tile(P.reference_posture_rad, (3, 1)))
    np.testing.assert_array_equal(omega[:3], 0.0)
    assert np.all(np.abs(omega[3:]) <= 0.5) and np.any(omega[3:] != 0.0)
    hands = np.stack([np.asarray(jaxarm.endpoint(P, q)) for q in theta])
    # a rotation of at most 8 deg per joint moves the hand by at most 8 deg x (sum of lever arms)
    lever = float(np.sum(np.asarray(P.link_lengths_m)))
    assert np.all(np.linalg.norm(d.targets[3:] - hands[3:], axis=1) <= 3 * np.radians(8.0) * lever)
    again = datasets.closed_loop_reaches(P, n_long=3, n_short=4, short_rotation_deg=8.0, short_speed_rad_s=0.5,
                                         seed=7)
    np.testing.assert_array_equal(again.targets, d.targets)

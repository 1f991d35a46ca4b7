"""jaxarm.muscles against independent references: the closed forms (E4)/(E5) of docs/arm_model.md §2, autodiff,
the published curve values, and the sign table of the moment arms."""

import dataclasses
import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxarm as ja


@pytest.fixture(autouse=True, scope="module")
def float64_enabled():
    with jax.enable_x64(True):
        yield


def params64():
    return ja.default_params(jnp.float64)


def rom_grid(p, n=6):
    lo, hi = np.asarray(p.joint_lower_rad), np.asarray(p.joint_upper_rad)
    return jnp.asarray(list(itertools.product(*[np.linspace(lo[k], hi[k], n) for k in range(3)])))


# Attachment distances of docs/arm_model.md §4, m (the references below are written from the spec, not the code).
G1, S1, G2, S2, G3, S3, G4, S4 = 0.055, 0.080, 0.055, 0.110, 0.090, 0.030, 0.070, 0.030
W51, W52, W61, W62 = 0.040, 0.045, 0.040, 0.045
G7, S7, G8, S8, W91, W92 = 0.050, 0.048, 0.210, 0.050, 0.050, 0.030
L1, L2 = 0.31, 0.27


def closed_form_lengths(theta):
    """(E4)."""
    t1, t2, t3 = theta
    c = np.cos
    return np.sqrt(np.array([
        G1**2 + S1**2 + 2 * G1 * S1 * c(t1),
        G2**2 + S2**2 - 2 * G2 * S2 * c(t1),
        G3**2 + S3**2 + 2 * G3 * S3 * c(t2),
        G4**2 + S4**2 - 2 * G4 * S4 * c(t2),
        W51**2 + W52**2 + L1**2 + 2 * W51 * L1 * c(t1) + 2 * W52 * L1 * c(t2) + 2 * W51 * W52 * c(t1 + t2),
        W61**2 + W62**2 + L1**2 - 2 * W61 * L1 * c(t1) - 2 * W62 * L1 * c(t2) + 2 * W61 * W62 * c(t1 + t2),
        G7**2 + S7**2 + 2 * G7 * S7 * c(t3),
        G8**2 + S8**2 - 2 * G8 * S8 * c(t3),
        W91**2 + W92**2 + L2**2 + 2 * W91 * L2 * c(t2) + 2 * W92 * L2 * c(t3) + 2 * W91 * W92 * c(t2 + t3),
    ]))


def closed_form_moment_arms(theta):
    """(E5)."""
    t1, t2, t3 = theta
    s = np.sin
    l = closed_form_lengths(theta)
    r = np.zeros((9, 3))
    r[0, 0] = G1 * S1 * s(t1) / l[0]
    r[1, 0] = -G2 * S2 * s(t1) / l[1]
    r[2, 1] = G3 * S3 * s(t2) / l[2]
    r[3, 1] = -G4 * S4 * s(t2) / l[3]
    r[4, 0] = (W51 * L1 * s(t1) + W51 * W52 * s(t1 + t2)) / l[4]
    r[4, 1] = (W52 * L1 * s(t2) + W51 * W52 * s(t1 + t2)) / l[4]
    r[5, 0] = -(W61 * L1 * s(t1) - W61 * W62 * s(t1 + t2)) / l[5]
    r[5, 1] = -(W62 * L1 * s(t2) - W61 * W62 * s(t1 + t2)) / l[5]
    r[6, 2] = G7 * S7 * s(t3) / l[6]
    r[7, 2] = -G8 * S8 * s(t3) / l[7]
    r[8, 1] = (W91 * L2 * s(t2) + W91 * W92 * s(t2 + t3)) / l[8]
    r[8, 2] = (W92 * L2 * s(t3) + W91 * W92 * s(t2 + t3)) / l[8]
    return r


def test_point_based_lengths_equal_closed_form_e4():
    p = params64()
    grid = rom_grid(p)
    lengths = np.asarray(jax.jit(jax.vmap(lambda t: ja.muscle_lengths(p, t)))(grid))
    reference = np.stack([closed_form_lengths(t) for t in np.asarray(grid)])
    np.testing.assert_allclose(lengths, reference, rtol=0, atol=1e-14)


def test_moment_arms_equal_closed_form_e5_and_minus_jacfwd_of_lengths():
    p = params64()
    grid = rom_grid(p)
    arms = np.asarray(jax.jit(jax.vmap(lambda t: ja.moment_arms(p, t)))(grid))
    reference = np.stack([closed_form_moment_arms(t) for t in np.asarray(grid)])
    autodiff = -np.asarray(jax.jit(jax.vmap(jax.jacfwd(lambda t: ja.muscle_lengths(p, t))))(grid))
    np.testing.assert_allclose(arms, reference, rtol=0, atol=1e-15)
    np.testing.assert_allclose(arms, autodiff, rtol=0, atol=1e-15)


def test_moment_arms_equal_minus_jacfwd_with_off_axis_attachments():
    # The closed-form Jacobian must not depend on attachments lying on the link axes.
    p = params64()
    key = jax.random.PRNGKey(3)
    p = dataclasses.replace(p, origin_points_m=p.origin_points_m + 0.02 * jax.random.normal(key, (9, 2)),
                            insertion_points_m=p.insertion_points_m - 0.02 * jax.random.normal(key, (9, 2)))
    grid = rom_grid(p, 3)
    arms = jax.jit(jax.vmap(lambda t: ja.moment_arms(p, t)))(grid)
    autodiff = jax.jit(jax.vmap(jax.jacfwd(lambda t: ja.muscle_lengths(p, t))))(grid)
    assert np.abs(np.asarray(arms)).min(axis=0).max() > 0.005  # every muscle spans something, off-axis too
    np.testing.assert_allclose(arms, -autodiff, rtol=0, atol=1e-15)


def test_moment_arm_signs_over_the_range_of_motion():
    """Flexors 1, 3, 5, 7, 9 have r > 0 and extensors 2, 4, 6, 8 r < 0 on every joint they span; only
    muscle 6 may flip to a weak elbow flexor (docs/arm_model.md §2), and unspanned joints have r = 0."""
    p = params64()
    arms = np.asarray(jax.jit(jax.vmap(lambda t: ja.moment_arms(p, t)))(rom_grid(p, 9)))
    spans = np.array([[1, 0, 0], [1, 0, 0], [0, 1, 0], [0, 1, 0], [1, 1, 0], [1, 1, 0],
                      [0, 0, 1], [0, 0, 1], [0, 1, 1]], bool)
    sign = np.array([1, -1, 1, -1, 1, -1, 1, -1, 1])
    assert np.all(arms[:, ~spans] == 0.0)
    signed = arms * sign[None, :, None]
    flipped = (signed <= 0) & spans[None]
    assert not flipped[:, [0, 1, 2, 3, 4, 6, 7, 8]].any()
    assert not flipped[:, 5, 0].any()
    assert 0.0 < flipped[:, 5, 1].mean() < 0.1  # muscle 6 on the elbow: a small part of the range
    assert arms[:, 5, 1].max() < 0.003


def test_reference_posture_moment_arms_match_the_spec_table():
    arms_cm = 100 * np.asarray(ja.moment_arms(params64(), jnp.radians(jnp.array([80.0, 80.0, 50.0]))))
    table = {(0, 0): 4.14, (1, 0): -5.22, (2, 1): 2.67, (3, 1): -2.90, (4, 0): 3.95, (4, 1): 4.42,
             (5, 0): -3.93, (5, 1): -4.44, (6, 2): 2.07, (7, 2): -4.42, (8, 1): 4.83, (8, 2): 2.46}
    for (i, j), value in table.items():
        assert arms_cm[i, j] == pytest.approx(value, abs=0.006)


def test_curve_values_published_by_de_groote_and_thelen():
    assert float(ja.force_length(1.0)) == pytest.approx(1.0, abs=1e-6)
    assert float(ja.force_length(0.65)) == pytest.approx(0.52, abs=0.01)
    assert float(ja.force_length(1.35)) == pytest.approx(0.48, abs=0.01)
    assert float(ja.force_velocity(0.0)) == pytest.approx(1.0, abs=1e-5)
    assert float(ja.force_velocity(-1.0)) == pytest.approx(0.0, abs=1e-4)
    assert float(ja.force_velocity(1.0)) == pytest.approx(1.794, abs=1e-3)
    assert float(jax.grad(ja.force_velocity)(0.0)) == pytest.approx(2.45, abs=0.01)  # -d1 d2 / sqrt(1 + d3^2)
    assert float(ja.force_velocity(-1.5)) == 0.0  # faster than v_max: no pushing
    assert float(ja.passive_force(1.0)) == 0.0
    assert float(ja.passive_force(0.7)) == 0.0
    assert float(ja.passive_force(1.6)) == pytest.approx(1.0, abs=1e-12)


def test_force_length_peaks_near_optimal_length_and_vanishes_far_from_it():
    l_norm = jnp.linspace(0.0, 2.0, 2001)
    f = np.asarray(ja.force_length(l_norm))
    assert np.all(np.isfinite(f)) and np.all(f >= 0)
    assert abs(float(l_norm[np.argmax(f)]) - 1.0) < 0.03
    assert f.max() < 1.01
    assert np.all(np.isfinite(np.asarray(jax.jit(jax.vmap(jax.grad(ja.force_length)))(l_norm))))


def test_fiber_state_at_the_reference_posture_is_the_operating_point():
    p = params64()
    l_norm, v_norm = ja.fiber_state(p, p.reference_posture_rad, jnp.zeros(3))
    np.testing.assert_allclose(l_norm, 0.9, atol=1e-14)
    np.testing.assert_allclose(v_norm, 0.0, atol=0)


def test_fiber_velocity_is_the_time_derivative_of_length():
    p = params64()
    theta, omega = jnp.array([0.7, 1.1, 0.4]), jnp.array([1.3, -0.8, 2.1])
    _, v_norm = ja.fiber_state(p, theta, omega)
    _, length_rate = jax.jvp(lambda t: ja.muscle_lengths(p, t), (theta,), (omega,))
    v_max = p.max_contraction_velocity_lopt_per_s * p.optimal_fiber_length_m
    np.testing.assert_allclose(v_norm, length_rate / v_max, rtol=1e-13)


def test_muscle_force_is_activation_times_gain_plus_passive():
    p = params64()
    theta, omega = jnp.radians(jnp.array([140.0, 20.0, 95.0])), jnp.array([0.5, -1.0, 2.0])
    activation = jnp.linspace(0.0, 1.0, 9)
    forces = ja.muscle_forces(p, ja.ArmState(theta, omega, activation))
    gain = ja.active_force_gain(p, theta, omega)
    passive = ja.passive_muscle_force(p, theta)
    np.testing.assert_allclose(forces, activation * gain + passive, rtol=1e-14)
    assert np.all(np.asarray(passive) >= 0) and np.asarray(passive).max() > 0  # stretched muscles here
    l_norm, v_norm = ja.fiber_state(p, theta, omega)
    expected = p.max_isometric_force_n * (activation * ja.force_length(l_norm) * ja.force_velocity(v_norm)
                                          + ja.passive_force(l_norm))
    np.testing.assert_allclose(forces, expected, rtol=1e-14)


def test_no_passive_force_at_the_reference_posture():
    p = params64()
    np.testing.assert_array_equal(ja.passive_muscle_force(p, p.reference_posture_rad), np.zeros(9))


def test_attachment_points_span_each_muscle_length():
    p = params64()
    theta = jnp.array([0.4, 1.9, 1.2])
    origins, insertions = ja.muscle_attachment_points(p, theta)
    np.testing.assert_allclose(np.linalg.norm(insertions - origins, axis=1), ja.muscle_lengths(p, theta),
                               rtol=1e-15)
    joints = ja.joint_positions(p, theta)
    # muscle 9 runs from the upper arm (0.05 m before the elbow) to the hand (0.03 m past the wrist)
    upper_arm = (joints[1] - joints[0]) / L1
    hand = (joints[3] - joints[2]) / 0.15
    np.testing.assert_allclose(origins[8], joints[1] - W91 * upper_arm, atol=1e-15)
    np.testing.assert_allclose(insertions[8], joints[2] + W92 * hand, atol=1e-15)


def test_bad_shapes_raise_naming_the_argument():
    p = params64()
    with pytest.raises(ValueError, match=r"theta must have shape \(3,\), got \(2,\)"):
        ja.muscle_lengths(p, jnp.zeros(2))
    with pytest.raises(ValueError, match=r"omega must have shape \(3,\)"):
        ja.fiber_state(p, jnp.zeros(3), jnp.zeros((3, 1)))
    with pytest.raises(ValueError, match=r"activation must have shape \(9,\), got \(8,\)"):
        ja.muscle_forces(p, ja.ArmState(jnp.zeros(3), jnp.zeros(3), jnp.zeros(8)))

"""The MSAP closed loop (experiments.control) driven by hand-built controllers with known outputs.

Every test uses the same two policy functions and shapes, so the loop compiles once (plus once for the
population version)."""

import json
import os
import pathlib
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxarm
from experiments import control, cpu_devices
from jaxneat import recurrent_step_one

ROOT = pathlib.Path(__file__).resolve().parent.parent
P = jaxarm.default_params()
STEPS = 4
rollout_jit = jax.jit(jaxarm.rollout)  # an eager rollout would compile its scan at every call
control_step_jit = jax.jit(jaxarm.control_step)
recurrent_step_one_jit = jax.jit(recurrent_step_one)


def constant(config, params, obs):
    return params


def scripted(config, params, obs, dtheta):
    """Excitation = base where a rotation was commanded (zero where MSAP zeroed it) + gain x previous."""
    base, gain = params
    return jnp.where(jnp.any(dtheta != 0.0), base, 0.0) + gain * obs.previous_excitation


def policies(dtheta=0.01, base=0.0, gain=0.0):
    pa = control.Policy(constant, None, jnp.full(3, dtheta, P.dtype))
    aa = control.Policy(scripted, None, (jnp.broadcast_to(jnp.asarray(base, P.dtype), (9,)),
                                         jnp.asarray(gain, P.dtype)))
    return pa, aa


def targets_near_start(offsets):
    hand = np.asarray(jaxarm.endpoint(P, P.reference_posture_rad))
    return jnp.asarray(hand + np.asarray(offsets), P.dtype)


TARGETS = targets_near_start([[0.1, 0.0], [0.0, -0.1]])


def test_constant_controller_equals_open_loop_rollout():
    excitation = jnp.linspace(0.0, 0.2, 9).astype(P.dtype)
    pa, aa = policies(base=excitation)
    start = jaxarm.rest_state(P)
    traj = control.run_reaches(P, pa, aa, start, TARGETS, steps=STEPS)
    rollout = rollout_jit(P, start, jnp.tile(excitation, (STEPS, 1)))
    assert traj.theta.shape == (STEPS, 2, 3) and traj.excitation.shape == (STEPS, 2, 9)
    for i in range(2):
        np.testing.assert_allclose(traj.theta[:, i], rollout.theta, atol=1e-6)
        np.testing.assert_allclose(traj.activation[:, i], rollout.activation, atol=1e-6)
    hands = np.stack([np.asarray(jaxarm.endpoint(P, q)) for q in rollout.theta])
    np.testing.assert_allclose(traj.hand[:, 0], hands, atol=1e-6)
    np.testing.assert_allclose(traj.error_m[:, 1], np.linalg.norm(hands - np.asarray(TARGETS[1]), axis=-1),
                               atol=1e-6)
    speed = [np.linalg.norm(np.asarray(jaxarm.endpoint_jacobian(P, q)) @ np.asarray(w))
             for q, w in zip(rollout.theta, rollout.omega)]
    np.testing.assert_allclose(traj.speed_mps[:, 0], speed, rtol=1e-4, atol=1e-7)
    np.testing.assert_allclose(traj.dtheta, np.full((STEPS, 2, 3), 0.01), atol=1e-7)
    assert np.all(traj.commanded)


def test_epsilon_rule_zeroes_the_rotation_inside_the_stop_radius():
    pa, aa = policies(base=0.1)
    # target 0 is 1 mm from the hand: inside epsilon = 2 mm, outside epsilon = 0.5 mm
    targets = targets_near_start([[0.001, 0.0], [0.1, 0.0]])
    start = jaxarm.rest_state(P)
    inside = control.run_reaches(P, pa, aa, start, targets, steps=STEPS, epsilon_m=0.002)
    assert not np.any(inside.commanded[:, 0]) and np.all(inside.commanded[:, 1])
    np.testing.assert_array_equal(inside.dtheta[:, 0], 0.0)
    np.testing.assert_array_equal(inside.excitation[:, 0], 0.0)
    # no excitation, at rest, at the operating point: that arm does not move
    np.testing.assert_allclose(inside.theta[:, 0], np.tile(P.reference_posture_rad, (STEPS, 1)), atol=1e-6)
    outside = control.run_reaches(P, pa, aa, start, targets, steps=STEPS, epsilon_m=0.0005)
    assert bool(outside.commanded[0, 0])
    np.testing.assert_allclose(outside.excitation[0, 0], 0.1)


def test_previous_excitation_is_fed_back():
    pa, aa = policies(base=0.01, gain=1.0)
    traj = control.run_reaches(P, pa, aa, jaxarm.rest_state(P), TARGETS, steps=STEPS)
    np.testing.assert_allclose(traj.excitation[:, 0, 0], 0.01 * np.arange(1, STEPS + 1), rtol=1e-5)


def population_case():
    """(levels, Position-Angle stage, a population of 3 scripted Angle-Activation stages, one start per target)."""
    theta = jnp.stack([P.reference_posture_rad, P.reference_posture_rad + 0.2])
    starts = jaxarm.ArmState(theta, jnp.zeros((2, 3), P.dtype), jnp.zeros((2, 9), P.dtype))
    levels = jnp.asarray([[0.0] * 9, [0.05] * 9, [0.1] * 9], P.dtype)
    pa, _ = policies()
    return levels, pa, control.Policy(scripted, None, (levels, jnp.zeros(3, P.dtype))), starts


def test_per_target_starts_and_population_match_single_runs():
    levels, pa, population_aa, starts = population_case()
    population = control.run_reaches_population(P, pa, population_aa, starts, TARGETS, steps=STEPS)
    assert population.theta.shape == (STEPS, 3, 2, 3)
    for member in range(3):
        batch = control.run_reaches(P, *policies(base=levels[member]), starts, TARGETS, steps=STEPS)
        np.testing.assert_allclose(population.theta[:, member], batch.theta, atol=1e-6)
        for i in range(2):
            rollout = rollout_jit(P, jaxarm.ArmState(*(x[i] for x in starts)), jnp.tile(levels[member], (STEPS, 1)))
            np.testing.assert_allclose(batch.theta[:, i], rollout.theta, atol=1e-6)


def test_bad_arguments_are_named():
    pa, aa = policies()
    start = jaxarm.rest_state(P)
    with pytest.raises(ValueError, match="targets"):
        control.run_reaches(P, pa, aa, start, jnp.zeros(2), steps=2)
    with pytest.raises(ValueError, match="steps"):
        control.run_reaches(P, pa, aa, start, jnp.zeros((1, 2)), steps=0)
    with pytest.raises(ValueError, match="epsilon_m"):
        control.run_reaches(P, pa, aa, start, jnp.zeros((1, 2)), steps=2, epsilon_m=-1.0)
    with pytest.raises(ValueError, match="start_state"):
        control.run_reaches(P, pa, aa, jaxarm.ArmState(jnp.zeros((3, 3)), jnp.zeros((3, 3)), jnp.zeros((3, 9))),
                            jnp.zeros((2, 2)), steps=2)
    with pytest.raises(ValueError, match="population"):
        control.run_reaches_population(P, pa, aa, start, jnp.zeros((1, 2)), steps=2, population="nets")


def recurrent_angle_activation(size):
    """A population of random recurrent Angle-Activation genomes (3 dtheta inputs -> 9 excitations; hidden
    nodes, backward connections and self-loops) and its features (excitations = 0.2 x outputs)."""
    from experiments.features import AngleActivationFeatures
    from jaxneat import compile_recurrent
    from test_recurrent import SMOOTH, random_recurrent_population

    pop = random_recurrent_population(np.random.default_rng(4), size, 3, 9, 20, 96, 4)
    pop.conn_weight *= 0.5  # a milder network: the comparisons below measure rounding, not chaos
    f = AngleActivationFeatures.for_arm(P, inputs=("dtheta",), excitation_scale=0.2)
    return compile_recurrent(pop, activations=SMOOTH), f


def python_loop(net, f, target, steps, reset_memory=False):
    """(excitations (steps, 9), theta (steps, 3)) of one reach from rest, step by step in Python: the
    constant Position-Angle stage of `policies`, then one `recurrent_step_one` per control step."""
    state, previous = jaxarm.rest_state(P), jnp.zeros(9, P.dtype)
    memory = jnp.zeros(net.node_bias.shape, jnp.float32)
    excitations, thetas = [], []
    for _ in range(steps):
        obs = control.observe(P, state, target, previous)
        dtheta = jnp.full(3, 0.01, P.dtype)  # every target is farther than epsilon
        if reset_memory:
            memory = jnp.zeros_like(memory)
        memory, y = recurrent_step_one_jit(net, memory, f.encode(obs, dtheta, P))
        previous = jnp.clip(f.decode(y), 0.0, 1.0)
        state = control_step_jit(P, state, previous)
        excitations.append(np.asarray(previous))
        thetas.append(np.asarray(state.theta))
    return np.array(excitations), np.array(thetas)


def test_recurrent_policy_carries_its_memory_through_the_loop():
    nets, f = recurrent_angle_activation(3)
    pa, _ = policies()
    population = control.run_reaches_population(P, pa, control.network_policy(nets, f, P), jaxarm.rest_state(P),
                                                TARGETS, steps=STEPS)
    assert population.excitation.shape == (STEPS, 3, 2, 9)
    moved = 0.0
    for member in range(3):
        net = jax.tree.map(lambda a: a[member], nets)
        single = control.run_reaches(P, pa, control.network_policy(net, f, P), jaxarm.rest_state(P), TARGETS,
                                     steps=STEPS)
        for i in range(2):  # every reach starts from zero node values
            excitation, theta = python_loop(net, f, TARGETS[i], STEPS)
            # The loop fuses the same float32 arithmetic differently (a vmapped matrix product, FMA): each
            # pre-activation (<= 20 terms |w v| < 2) moves by < 20 * 2 * 6e-8 = 2.4e-6, times a slope <= 1.23
            # and the 0.2 scale: < 1e-6 in an excitation per step, and 4 steps of these mild networks barely
            # amplify it; the joint angles (~1 rad) integrate the excitations at float32 resolution (1.2e-7).
            # Seen on an AVX-512 Xeon: 4.5e-8 and 1.2e-7.
            for traj in (single.excitation[:, i], population.excitation[:, member, i]):
                np.testing.assert_allclose(traj, excitation, rtol=0, atol=2e-6)
            for traj in (single.theta[:, i], population.theta[:, member, i]):
                np.testing.assert_allclose(traj, theta, rtol=0, atol=1e-6)
            forgetful, _ = python_loop(net, f, TARGETS[i], STEPS, reset_memory=True)
            moved = max(moved, float(np.abs(forgetful - excitation).max()))
    assert moved > 1e-3  # without the carried node values the excitations differ: the memory is used
    with pytest.raises(TypeError, match="stateful"):
        control.network_policy(jax.tree.map(lambda a: a[0], nets), f, P)(None, None)


# Input/output scaling of the network policies (experiments.features)


def toward_target(config, params, obs):
    """A second Position-Angle function: a rotation proportional to the target's offset."""
    return params * jnp.stack([obs.target_rel[0], obs.target_rel[1], obs.target_rel[0]])


def test_pairs_as_one_program_compile_once_and_match_their_own_programs():
    pa, aa = policies(base=0.02)
    other_pa = control.Policy(toward_target, None, jnp.asarray(0.5, P.dtype))
    nets, f = recurrent_angle_activation(1)
    recurrent = control.network_policy(jax.tree.map(lambda a: a[0], nets), f, P)  # a stateful branch
    pairs = [(pa, aa), (other_pa, recurrent)]  # the first pair's own program is the tests' above
    start = jaxarm.rest_state(P)
    compiled = control._run._cache_size()
    shared = [control.run_reaches(P, a, b, start, TARGETS, steps=STEPS) for a, b in control.as_one_program(pairs)]
    assert control._run._cache_size() == compiled + 1
    for (a, b), traj in zip(pairs, shared):
        own = control.run_reaches(P, a, b, start, TARGETS, steps=STEPS)
        # another program of the same float32 arithmetic: the tolerances of the tests above; toward_target's
        # rotation is 0.5 x the hand's offset, and a joint angle within 1e-6 rad moves the hand (links of
        # 0.73 m in all) by < 0.73e-6 m: < 4e-7 rad, plus rounding
        np.testing.assert_allclose(traj.dtheta, own.dtheta, rtol=0, atol=5e-7)
        np.testing.assert_allclose(traj.excitation, own.excitation, rtol=0, atol=2e-6)
        np.testing.assert_allclose(traj.theta, own.theta, rtol=0, atol=1e-6)
    # the pairs really differ: each ran its own branches
    for field in ("dtheta", "excitation"):
        assert np.abs(np.asarray(getattr(shared[0], field)) - np.asarray(getattr(shared[1], field))).max() > 1e-3


SPLIT_POPULATION = textwrap.dedent("""
    import json, sys
    import jax
    jax.config.update("jax_num_cpu_devices", 2)
    import numpy as np
    sys.path.insert(0, "tests")
    from test_control import P, STEPS, TARGETS, control, population_case

    _, pa, population_aa, starts = population_case()  # 3 members: padded to 4
    split = control.run_reaches_population(P, pa, population_aa, starts, TARGETS, steps=STEPS, devices=jax.devices())
    print(json.dumps({"devices": len(split.theta.sharding.device_set), "theta": np.asarray(split.theta).tolist()}))
""")


def test_a_population_split_over_devices_matches_one_device():
    env = {key: value for key, value in os.environ.items() if key not in ("XLA_FLAGS", "JAX_NUM_CPU_DEVICES")}
    done = subprocess.run([sys.executable, "-c", SPLIT_POPULATION], capture_output=True, text=True, cwd=ROOT,
                          env={**env, "PYTHONPATH": str(ROOT)}, timeout=300)
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout.strip().splitlines()[-1])
    _, pa, population_aa, starts = population_case()
    whole = np.asarray(control.run_reaches_population(P, pa, population_aa, starts, TARGETS, steps=STEPS).theta)
    split = np.asarray(result["theta"])
    assert result["devices"] == 2 and split.shape == whole.shape == (STEPS, 3, 2, 3)
    np.testing.assert_allclose(split, whole, rtol=0, atol=1e-6)  # programs of other shapes: float32 rounding
    assert np.ptp(split[-1, :, 0, 0]) > 1e-3  # the members differ by far more


def test_the_command_line_asks_for_one_cpu_device_per_core_unless_told():
    probe = "from experiments import cpu_devices; n = cpu_devices.configure(); import jax; print(n, len(jax.devices()))"
    env = {key: value for key, value in os.environ.items() if key not in ("XLA_FLAGS", "JAX_NUM_CPU_DEVICES")}
    outputs = []
    for extra in ({}, {"JAX_NUM_CPU_DEVICES": "1"}):
        done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, cwd=ROOT,
                              env={**env, **extra, "PYTHONPATH": str(ROOT)}, timeout=120)
        assert done.returncode == 0, done.stderr
        outputs.append(done.stdout.split())
    cores = cpu_devices.usable_cores()
    assert outputs == [[str(cores), str(cores)], ["None", "1"]]

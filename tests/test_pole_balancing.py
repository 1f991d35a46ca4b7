"""experiments.envs.pole_balancing (population episodes, damping fitness, generalisation) with hand-written
controllers against a plain-Python loop, and the double pole benchmark's command line and run loop."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_double_pole import LQR_GAINS, reference_decision

from experiments.bench import double_pole as bench
from experiments.envs import double_pole as dp
from experiments.envs import pole_balancing as pb
from jaxneat import NEAT, NEATConfig

P = dp.DoublePoleParams()
SCALE = np.array(dp.INPUT_SCALE)
DT = P.dt * P.substeps  # s per decision


# ---- hand-written controllers: nets = a gain matrix (P, 6) on the physical state -------------------------

def _linear_init(nets, batch_shape):
    return ()


def _linear_step(gains, carry, x):  # x: scaled inputs (P, B, 6)
    u = jnp.clip(-jnp.einsum("pbi,pi->pb", x * jnp.asarray(SCALE, x.dtype), gains), -1.0, 1.0)
    return carry, ((u + 1.0) / 2.0)[..., None]


LINEAR = pb.Controller(_linear_init, _linear_step)


def _differencing_init(gains, batch_shape):
    return jnp.full((*batch_shape, 3), jnp.nan)  # no previous positions yet


def _differencing_step(gains, previous, x):  # x: scaled positions (P, B, 3); memory: the previous ones
    positions = x * jnp.asarray(SCALE[[0, 2, 4]], x.dtype)
    rates = jnp.where(jnp.isnan(previous), 0.0, (positions - previous) / DT)
    state = jnp.stack([positions[..., 0], rates[..., 0], positions[..., 1], rates[..., 1], positions[..., 2],
                       rates[..., 2]], axis=-1)
    u = jnp.clip(-jnp.einsum("pbi,pi->pb", state, gains), -1.0, 1.0)
    return positions, ((u + 1.0) / 2.0)[..., None]


DIFFERENCING = pb.Controller(_differencing_init, _differencing_step)


def reference_episode(gains, q, max_steps, memory=False):
    """Plain floats: (decisions balanced, damping sum over the last 100 balanced decisions)."""
    q, previous, steps, terms = list(q), None, 0, []
    while steps < max_steps:
        if memory:
            positions = [q[0], q[2], q[4]]
            rates = [0.0] * 3 if previous is None else [(a - b) / DT for a, b in zip(positions, previous)]
            previous = positions
            state = [positions[0], rates[0], positions[1], rates[1], positions[2], rates[2]]
        else:
            state = q
        output = (max(-1.0, min(1.0, -sum(k * v for k, v in zip(gains, state)))) + 1.0) / 2.0
        q = reference_decision(P, q, 2.0 * output - 1.0)
        if abs(q[0]) > P.track_half_length or abs(q[2]) > P.failure_angle or abs(q[4]) > P.failure_angle:
            break
        steps += 1
        terms.append(abs(q[0]) + abs(q[1]) + abs(q[2]) + abs(q[3]))
    return steps, sum(terms[-100:])


GAINS = np.array([LQR_GAINS, np.multiply(LQR_GAINS, 0.8), [0.0, 0.0, -5.0, 0.0, 0.0, 0.0], np.zeros(6)])


@pytest.mark.parametrize("velocities, controller", [(True, LINEAR), (False, DIFFERENCING)],
                         ids=["velocities", "positions-with-memory"])
def test_episodes_match_a_plain_python_loop(velocities, controller):
    starts = np.stack([dp.initial_state(P).q, dp.generalization_start_states()[312],
                       dp.generalization_start_states()[7]]).astype(np.float64)
    with jax.enable_x64(True):
        episodes = pb.run_episodes(P, controller, jnp.asarray(GAINS), jnp.broadcast_to(starts, (4, 3, 6)),
                                   max_steps=400, velocities=velocities, track_damping=True)
        steps, damping = np.asarray(episodes.steps), np.asarray(episodes.damping)
    for p in range(4):
        for b in range(3):
            want_steps, want_damping = reference_episode(GAINS[p], starts[b], 400, memory=not velocities)
            assert steps[p, b] == want_steps, (p, b)
            if want_steps >= 100:  # the window is full; float64 sums of the same terms
                np.testing.assert_allclose(damping[p, b], want_damping, rtol=1e-9)
    assert steps[0, 0] == 400 and steps[3, 0] < 100  # the LQR gain balances, doing nothing does not
    assert int(episodes.decisions) == 400


def test_loop_stops_when_every_episode_has_failed():
    starts = pb.standard_starts(P, 3)
    gains = jnp.asarray(np.stack([np.zeros(6), [0.0, 0, -5.0, 0, 0, 0], np.zeros(6)]))
    episodes = pb.run_episodes(P, LINEAR, gains, starts, max_steps=100_000, velocities=True)
    last = int(np.max(episodes.steps))
    assert last < 200
    assert int(episodes.decisions) == last + 1  # the decision on which the last episode failed, then stop
    longer = pb.run_episodes(P, LINEAR, gains, starts, max_steps=100_000, velocities=True, unroll=4)
    np.testing.assert_array_equal(longer.steps, episodes.steps)  # unrolling changes only the loop shape
    assert last + 1 <= int(longer.decisions) < last + 1 + 4


def test_damping_fitness_formula():
    steps = jnp.asarray([0, 50, 99, 100, 600, 1000])
    damping = jnp.asarray([0.0, 1.0, 2.0, 3.0, 1.5, 0.25])
    want = [0.0, 0.005, 0.0099, 0.01 + 0.9 * 0.75 / 3.0, 0.06 + 0.9 * 0.75 / 1.5, 0.1 + 0.9 * 0.75 / 0.25]
    np.testing.assert_allclose(pb.damping_fitness(steps, damping), want, rtol=1e-6)


def test_generalization_scores_count_balanced_start_states():
    with jax.enable_x64(True):  # float64 like the plain-Python loop, so no outcome hinges on rounding
        gains = jnp.asarray(np.stack([LQR_GAINS, np.zeros(6)]))
        scores = pb.generalization_scores(P, DIFFERENCING, gains, 2, velocities=False)
        states = dp.generalization_start_states()
        per_state = pb.run_episodes(P, DIFFERENCING, gains, jnp.broadcast_to(states, (2, 625, 6)),
                                    max_steps=pb.GENERALIZATION_STEPS, velocities=False).steps
    np.testing.assert_array_equal(scores, np.sum(np.asarray(per_state) >= 1000, axis=-1))
    assert 0 < int(scores[0]) < 625  # a partial generaliser
    # zero force "balances" exactly the 5 start states at rest and upright (x varies): equilibria
    assert int(scores[1]) == 5
    for index in np.random.default_rng(0).choice(625, 12, replace=False):  # against the plain-Python loop
        want, _ = reference_episode(LQR_GAINS, np.asarray(states[index]), 1000, memory=True)
        assert int(per_state[0, index]) == want, index


def test_feed_forward_controllers_agree_on_neat_networks():
    config = NEATConfig.preset("paper", num_inputs=6, num_outputs=1, pop_size=30, node_add_prob=0.5,
                               conn_add_prob=0.5)
    neat = NEAT(config)
    state = neat.init(3)
    for generation in range(3):  # grow some hidden nodes and connections
        state, _ = neat.tell(state, np.random.default_rng(generation).uniform(size=30))
    nets = neat.networks(state)
    assert state.population.hidden_count().max() > 0
    x = jnp.asarray(np.random.default_rng(1).normal(size=(30, 4, 6)), jnp.float32)
    step = lambda controller, nets, x: controller.step(controller.prepare(nets), (), x)
    _, whole = step(pb.FEED_FORWARD, nets, x)
    _, each = step(pb.FEED_FORWARD_EACH, nets, x)
    np.testing.assert_allclose(whole, each, rtol=1e-5, atol=1e-6)  # two float32 evaluation orders
    index = np.array([4, 17])
    _, part = step(pb.FEED_FORWARD_EACH, bench._take(nets, index), x[index])
    np.testing.assert_allclose(part, each[index], rtol=1e-6, atol=1e-7)


def test_bang_bang_actions_use_full_force():
    outputs = jnp.asarray([[[0.2], [0.5], [0.51]]])
    np.testing.assert_array_equal(pb._actions(outputs, "bang_bang"), [[-1.0, -1.0, 1.0]])
    np.testing.assert_allclose(pb._actions(outputs, "continuous"), [[-0.6, 0.0, 0.02]], atol=1e-6)
    with pytest.raises(ValueError, match="action_mode"):
        pb.run_episodes(P, LINEAR, jnp.zeros((1, 6)), pb.standard_starts(P, 1), max_steps=1, velocities=True,
                        action_mode="pwm")


# ---- the benchmark ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("argv, message", [
    (["--velocities", "maybe"], "--velocities must be yes or no"),
    (["--velocities", "yes", "--runs", "0"], "--runs and --generations must be >= 1"),
    (["--velocities", "yes", "--action", "pwm"], "--action must be one of"),
    (["--velocities", "yes", "--pop", "1"], "--pop must be >= 2"),
    (["--velocities", "yes", "--json", "/nonexistent-folder/x.json"], "does not exist"),
])
def test_cli_user_errors_exit_2_with_one_line(argv, message, capsys):
    with pytest.raises(SystemExit) as exit_info:
        bench.main(argv)
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and "Traceback" not in err


def test_run_once_markov_and_non_markov_pipelines(tmp_path):
    small = {"pop_size": 20}
    markov = bench.run_once(bench.markov_task(), seed=0, generations=2, config_overrides=small, log=lambda *a, **k: None)
    assert markov["solved"] is False and markov["generations"] == 2 and markov["evaluations"] is None
    assert 0 < markov["best_steps"] < 100_000
    # the non-Markovian loop (damping fitness, 100,000-decision test of the best untested genome,
    # generalisation) run with feed-forward controllers, which cannot solve it: the loop itself is checked
    task = bench.non_markov_task(pb.FEED_FORWARD, pb.FEED_FORWARD_EACH, feed_forward=True)
    record = bench.run_once(task, seed=0, generations=2, config_overrides=small, log=lambda *a, **k: None)
    assert record["solved"] is False and record["best_steps"] <= pb.GRUAU_STEPS
    # and with the task's own recurrent networks (node values carried from decision to decision)
    recurrent = bench.run_once(bench.non_markov_task(), seed=0, generations=2, config_overrides=small,
                               log=lambda *a, **k: None)
    assert recurrent["solved"] is False and 0 < recurrent["best_steps"] <= pb.GRUAU_STEPS
    summary = bench.summarise([markov, record, {**markov, "solved": True, "evaluations": 300, "generalization": 10,
                                                "hidden_nodes": 1, "enabled_connections": 8},
                               {**markov, "solved": True, "evaluations": 500, "generalization": 30,
                                "hidden_nodes": 3, "enabled_connections": 10}])
    assert summary["runs"] == 4 and summary["failures"] == 2
    assert summary["mean_evaluations"] == 400 and summary["median_evaluations"] == 400
    assert summary["mean_generalization"] == 20 and summary["mean_hidden_nodes"] == 2
    json.dumps(summary)

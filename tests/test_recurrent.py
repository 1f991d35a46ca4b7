"""jaxneat.recurrent against a plain-Python step-by-step evaluator, a closed-form integrator, and the
recurrent evolution path (cycles and self-loops from add-connection, validation, JSON, drawing)."""

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxneat import (
    NEAT, ConfigError, Genome, NEATConfig, Population, compile_recurrent, genome_to_dict, load_genome,
    recurrent_state, recurrent_step, recurrent_step_one, save_genome, validate,
)
from jaxneat.activations import ACTIVATION_NAMES, activation_index
from jaxneat.draw import draw
from jaxneat.genome import NODE_BIAS, NODE_HIDDEN, NODE_INPUT, NODE_OUTPUT
from test_network import REFERENCE_ACTIVATIONS

SMOOTH = [ACTIVATION_NAMES.index(n) for n in ("steep_sigmoid", "sigmoid", "tanh", "sin", "gauss")]


def random_recurrent_population(rng, size, n_in, n_out, node_capacity, conn_capacity, max_hidden):
    """Random genomes with connections between any node and any non-input node (backward ones and
    self-loops included), some disabled, and garbage in the empty slots that must be ignored."""
    n_src = n_in + 1  # inputs and the bias node
    n_fixed = n_src + n_out
    pop = Population.empty(size, node_capacity, conn_capacity)
    for p in range(size):
        n_hidden = int(rng.integers(0, max_hidden + 1))
        ids = np.r_[np.arange(n_fixed), n_fixed + np.sort(rng.choice(1000, n_hidden, replace=False))]
        n = len(ids)
        pop.node_id[p, :n] = ids
        pop.node_kind[p, :n] = [NODE_INPUT] * n_in + [NODE_BIAS] + [NODE_OUTPUT] * n_out + [NODE_HIDDEN] * n_hidden
        pop.node_valid[p, :n] = True
        pop.node_activation[p, :n] = rng.choice(SMOOTH, n)
        pop.node_bias[p] = rng.normal(size=node_capacity)  # junk beyond n
        pop.node_response[p, :n] = rng.uniform(0.5, 1.5, n)
        pairs = [(int(a), int(b)) for a in ids for b in ids[n_src:] if rng.random() < 0.3][:conn_capacity]
        for c, (a, b) in enumerate(pairs):
            pop.conn_in[p, c], pop.conn_out[p, c] = a, b
            pop.conn_enabled[p, c] = rng.random() > 0.15
            pop.conn_valid[p, c] = True
            pop.conn_innovation[p, c] = c
        pop.conn_weight[p] = rng.normal(size=conn_capacity)
        pop.conn_in[p, len(pairs):] = rng.integers(-5, 2000, conn_capacity - len(pairs))
        pop.conn_out[p, len(pairs):] = rng.integers(-5, 2000, conn_capacity - len(pairs))
    return pop


def reference_step(pop, p, previous, x):
    """Plain-Python step of genome p (neat-python's two-buffer semantics): the node values by slot after one
    step from ``previous`` (by slot) with this step's inputs ``x``."""
    slots = [s for s in range(pop.node_capacity) if pop.node_valid[p, s]]
    slot_of = {int(pop.node_id[p, s]): s for s in slots}
    values = [float(v) for v in previous]
    inputs = sorted((int(pop.node_id[p, s]), s) for s in slots if pop.node_kind[p, s] == NODE_INPUT)
    for (_, s), v in zip(inputs, x):
        values[s] = float(v)
    for s in slots:
        if pop.node_kind[p, s] == NODE_BIAS:
            values[s] = 1.0
    new = list(values)
    for s in slots:
        if pop.node_kind[p, s] in (NODE_HIDDEN, NODE_OUTPUT):
            node = int(pop.node_id[p, s])
            total = sum(float(pop.conn_weight[p, c]) * values[slot_of[int(pop.conn_in[p, c])]]
                        for c in range(pop.conn_capacity)
                        if pop.conn_valid[p, c] and pop.conn_enabled[p, c] and int(pop.conn_out[p, c]) == node)
            pre = float(pop.node_bias[p, s]) + float(pop.node_response[p, s]) * total
            new[s] = REFERENCE_ACTIVATIONS[ACTIVATION_NAMES[pop.node_activation[p, s]]](pre)
    return new


def reference_outputs(pop, p, values):
    outputs = sorted((int(pop.node_id[p, s]), s) for s in range(pop.node_capacity)
                     if pop.node_valid[p, s] and pop.node_kind[p, s] == NODE_OUTPUT)
    return [values[s] for _, s in outputs]


def reference_run(pop, p, xs):
    """Outputs (steps, O) of genome p run from zero over the inputs xs (steps, I), in plain Python."""
    values, out = [0.0] * pop.node_capacity, []
    for x in xs:
        values = reference_step(pop, p, values, x)
        out.append(reference_outputs(pop, p, values))
    return np.array(out)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_recurrent_steps_match_the_plain_python_evaluator(seed):
    """40 steps on random recurrent genomes: every step from the device's own previous state (free-running
    comparisons of chaotic random networks would measure their Lyapunov exponent, not this code: one
    genome here doubles a 1e-8 difference every two steps)."""
    rng = np.random.default_rng(seed)
    pop = random_recurrent_population(rng, 7, 3, 2, 16, 64, 8)
    nets = compile_recurrent(pop, activations=SMOOTH)
    steps, batch = 40, 3
    xs = rng.uniform(-1, 1, (steps, batch, 3)).astype(np.float32)
    step = jax.jit(recurrent_step)
    state, changed = recurrent_state(nets, (batch,)), 0.0
    for x in xs:
        previous = np.asarray(state)
        state, y = step(nets, state, x)
        expected = np.array([[reference_step(pop, p, previous[p, b], x[b]) for b in range(batch)]
                             for p in range(pop.size)])
        # One step in float32: each pre-activation sums at most ~20 terms |w v| <~ 3, so its rounding error
        # is below 20 * 3 * 6e-8 = 4e-6, and an activation's slope (<= 1.23) keeps the values within 1e-5.
        computed = pop.node_valid & np.isin(pop.node_kind, (NODE_HIDDEN, NODE_OUTPUT))
        np.testing.assert_allclose(np.where(computed[:, None], state, 0), np.where(computed[:, None], expected, 0),
                                   rtol=0, atol=1e-5)
        np.testing.assert_allclose(y, expected[:, :, 4:6], rtol=0, atol=1e-5)  # outputs: slots 4 and 5
        changed = max(changed, float(np.abs(np.asarray(state) - previous)[:, :, 4:].max()))
    assert changed > 1e-2  # the values move from step to step: memory, not a fixed map


def test_per_genome_inputs_and_the_one_genome_form():
    rng = np.random.default_rng(5)
    pop = random_recurrent_population(rng, 5, 2, 3, 16, 48, 6)
    nets = compile_recurrent(pop, activations=SMOOTH)
    x = rng.uniform(-1, 1, (5, 4, 2)).astype(np.float32)  # each genome its own inputs
    state = recurrent_state(nets, (4,))
    for _ in range(3):
        state, y = recurrent_step(nets, state, x)
    one_state = jnp.zeros((5, 4, nets.node_bias.shape[1]))
    for _ in range(3):
        one_state, one_y = jax.vmap(recurrent_step_one)(nets, one_state, x)
    np.testing.assert_allclose(y, one_y, rtol=0, atol=1e-6)  # the same arithmetic, vmapped either way
    for p in range(5):  # genome p saw its own x[p] at all 3 steps
        for b in range(4):
            np.testing.assert_allclose(y[p, b], reference_run(pop, p, [x[p, b]] * 3)[-1], rtol=0, atol=1e-5)
    shared = recurrent_step(nets, recurrent_state(nets), x[0, 0])[1]
    assert shared.shape == (5, 3)
    with pytest.raises(ValueError, match="x has shape"):
        recurrent_step(nets, recurrent_state(nets, (4,)), x[..., :1])


def integrator_genome(self_weight):
    """Input 0, bias 1, output 2 (identity), hidden 3 (identity): in -> h (1), h -> h (self_weight),
    h -> out (1). So h_t = x_t + self_weight * h_(t-1) and out_t = h_(t-1)."""
    identity = activation_index("identity")
    return Genome(
        node_id=np.array([0, 1, 2, 3], np.int32), node_kind=np.array([NODE_INPUT, NODE_BIAS, NODE_OUTPUT,
                                                                      NODE_HIDDEN], np.int8),
        node_activation=np.full(4, identity, np.int8), node_bias=np.zeros(4, np.float32),
        node_response=np.ones(4, np.float32),
        conn_in=np.array([0, 3, 3], np.int32), conn_out=np.array([3, 3, 2], np.int32),
        conn_weight=np.array([1.0, self_weight, 1.0], np.float32), conn_enabled=np.ones(3, bool),
        conn_innovation=np.arange(3, dtype=np.int32))


def test_a_self_loop_integrates_its_input_in_closed_form():
    nets = compile_recurrent(Population.from_genomes([integrator_genome(1.0), integrator_genome(0.5)]))

    def run(nets, xs):
        def body(state, x):
            return recurrent_step(nets, state, x)
        return jax.lax.scan(body, recurrent_state(nets), xs)[1]

    xs = jnp.asarray(np.random.default_rng(0).integers(0, 4, (12, 1)), jnp.float32)
    out = np.asarray(jax.jit(run)(nets, xs))[:, :, 0]  # (steps, P)
    x = np.asarray(xs[:, 0])
    for p, decay in enumerate((1.0, 0.5)):
        h = np.zeros(len(x) + 1)
        for t in range(len(x)):
            h[t + 1] = x[t] + decay * h[t]
        np.testing.assert_allclose(out[:, p], h[:-1], rtol=1e-6)  # small integers: exact up to rounding


def recurrent_neat(**overrides):
    return NEAT(NEATConfig.preset("paper", num_inputs=2, num_outputs=1, pop_size=40, feed_forward=False,
                                  node_add_prob=0.3, conn_add_prob=0.6, **overrides))


def test_recurrent_evolution_makes_cycles_and_self_loops_and_keeps_the_invariants():
    neat = recurrent_neat()
    state = neat.init(0)
    rng = np.random.default_rng(0)
    for _ in range(25):
        state, _ = neat.tell(state, rng.uniform(0, 1, neat.config.pop_size))
        validate(state.population, feed_forward=False)
    pop = state.population
    self_loops = pop.conn_valid & (pop.conn_in == pop.conn_out)
    assert self_loops.any()
    with pytest.raises(ValueError, match="cycle"):
        validate(pop)  # as a feed-forward population it is invalid: cycles were made
    nets = neat.networks(state)
    assert nets.conn_weight.shape == pop.conn_weight.shape
    _, y = recurrent_step(nets, recurrent_state(nets, (3,)), jnp.ones((3, 2)))
    assert y.shape == (40, 3, 1) and np.all(np.isfinite(y))


def test_recurrent_genomes_round_trip_through_json_and_draw(tmp_path):
    genome = integrator_genome(0.5)
    save_genome(tmp_path / "g.json", genome, recurrent=True)
    data = json.loads((tmp_path / "g.json").read_text())
    assert data["network"] == "recurrent" and "previous step" in data["node_semantics"]
    loaded = load_genome(tmp_path / "g.json")
    for field in dataclasses.fields(Genome):
        if field.name != "fitness":
            np.testing.assert_array_equal(getattr(loaded, field.name), getattr(genome, field.name))
    (tmp_path / "ff.json").write_text(json.dumps(genome_to_dict(genome)))  # says feed-forward, has a cycle
    with pytest.raises(ValueError, match="cycle"):
        load_genome(tmp_path / "ff.json")
    draw(genome, tmp_path / "g.png")
    assert (tmp_path / "g.png").stat().st_size > 1000


def test_refinement_is_refused_for_recurrent_configs():
    with pytest.raises(ConfigError, match="^refine_every: must be 0 with feed_forward = false"):
        NEATConfig.preset("paper", num_inputs=2, num_outputs=1, feed_forward=False, refine_every=5)

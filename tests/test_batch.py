"""Batched independent NEAT runs (jaxneat.batch): a batched run equals the same runs alone, the evaluator
compiles once for a sweep, the sharded call over 4 (host) devices matches one device within float32
rounding, bad input errors."""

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

from jaxneat import NEAT, NEATConfig, forward_population
from jaxneat.batch import NEATBatch
from rounding import SHAPE_ATOL

ROOT = pathlib.Path(__file__).resolve().parent.parent
RNG = np.random.default_rng(0)
X = jnp.asarray(RNG.uniform(-1, 1, (12, 2)), jnp.float32)
Y = RNG.uniform(0, 1, (12, 3))


def outputs(nets):
    return forward_population(nets, X)


def score(out):
    return 1.0 / (1.0 + np.square(np.asarray(out, np.float64) - Y).reshape(len(out), -1).mean(axis=1))


def neat(pop_size):
    """Frequent structural mutation, so that three generations already change the topologies."""
    return NEAT(NEATConfig.preset("paper", num_inputs=2, num_outputs=3, pop_size=pop_size, node_add_prob=0.3,
                                  conn_add_prob=0.4))


def assert_same_state(a, b):
    for name, x in a.population.arrays().items():
        assert np.array_equal(x, getattr(b.population, name)), name
    assert np.array_equal(a.member_species, b.member_species)
    assert a.rng_state == b.rng_state and a.innovation == b.innovation and a.best_genome == b.best_genome
    strip = lambda history: [{k: v for k, v in h.items() if not k.endswith("_seconds")} for h in history]
    assert strip(a.history) == strip(b.history)


def test_a_batched_sweep_equals_its_runs_alone():
    """2 sizes x 2 seeds x 3 generations in one batch. Each run's host side (NEAT.tell) is exactly the run's
    own: fed the same fitness, batched and alone states are bit-identical every generation. Its device side
    gives the run's networks the outputs they get alone, within float32 rounding of a reordered sum."""
    small, large = neat(20), neat(33)
    plan = [(small, 0), (small, 1), (large, 0), (large, 1)]
    seeds = [s for _, s in plan]
    batch = NEATBatch([n for n, _ in plan])
    together, alone = batch.init(seeds), [n.init(s) for n, s in plan]
    alone_outputs = jax.jit(outputs)
    for _ in range(3):
        batched_outputs = batch.evaluate(outputs, batch.networks(together))
        for (n, _), state, out in zip(plan, alone, batched_outputs):
            np.testing.assert_allclose(out, alone_outputs(n.networks(state)), rtol=0, atol=SHAPE_ATOL)
        fitness = [score(out) for out in batched_outputs]
        together, _ = batch.tell(together, fitness)
        alone = [n.tell(state, f)[0] for (n, _), state, f in zip(plan, alone, fitness)]
        for a, b in zip(alone, together):
            assert_same_state(a, b)
    assert together[0].population.hidden_count().sum() + together[2].population.hidden_count().sum() > 0
    # The runs differ from each other: a mix-up of the slices could not pass.
    assert not np.array_equal(together[0].population.conn_weight, together[1].population.conn_weight)


def test_the_evaluator_compiles_once_for_every_run_and_generation():
    traces = []

    def device_fn(nets):  # its own, never compiled before
        traces.append(1)
        return jnp.sum(forward_population(nets, X), axis=(1, 2))

    n = neat(24)
    batch = NEATBatch([n, n, n])
    compiles, grown = [], 0
    for seeds in ([0, 1, 2], [3, 4, 5]):
        before = len(traces)
        states = batch.init(seeds)
        for _ in range(8):
            nets = batch.networks(states)
            fitness = batch.evaluate(device_fn, nets)
            states, infos = batch.tell(states, [f - f.min() for f in fitness])
            grown += sum(info["grown_nodes"] + info["grown_conns"] for info in infos)
        compiles.append(len(traces) - before)
    assert sum(s.population.hidden_count().sum() for s in states) > 0
    assert compiles[0] <= 1 + grown and compiles[0] <= 2 and compiles[1] == 0


SHARDED = textwrap.dedent("""
    import json, os
    os.environ["XLA_FLAGS"] = "--xla_force_host_platform_device_count=4"
    import jax, jax.numpy as jnp, numpy as np
    from jaxneat import NEAT, NEATConfig, forward_population
    from jaxneat.batch import NEATBatch

    x = jnp.asarray(np.random.default_rng(1).uniform(-1, 1, (10, 2)), jnp.float32)
    outputs = lambda nets: forward_population(nets, x)
    neats = [NEAT(NEATConfig.preset("paper", num_inputs=2, num_outputs=3, pop_size=size, node_add_prob=0.3,
                                    conn_add_prob=0.4)) for size in (21, 30)]
    states = []
    for n, seed in zip(neats, (0, 1)):  # evolved a little, so the shards hold different topologies
        state = n.init(seed)
        for _ in range(5):
            out = np.asarray(jax.jit(outputs)(n.networks(state)))
            state, _ = n.tell(state, 1 / (1 + np.square(out - 0.3).sum(axis=(1, 2))))
        states.append(state)
    results = {}
    for name, devices in (("four", jax.devices()), ("one", jax.devices()[:1])):
        batch = NEATBatch(neats, devices=devices)
        nets = batch.networks(states)
        results[name] = {"outputs": [o.tolist() for o in batch.evaluate(outputs, nets)],
                         "devices": len(nets.nets.conn_weight.sharding.device_set),
                         "genomes": nets.nets.size}
    print(json.dumps(results))
""")


def test_the_sharded_call_over_four_devices_matches_one_device():
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    done = subprocess.run([sys.executable, "-c", SHARDED], capture_output=True, text=True, env=env, cwd=ROOT,
                          timeout=300)
    assert done.returncode == 0, done.stderr
    results = json.loads(done.stdout.strip().splitlines()[-1])
    four, one = results["four"], results["one"]
    assert four["devices"] == 4 and one["devices"] == 1
    assert four["genomes"] == 52 and one["genomes"] == 51  # 51 genomes padded to a multiple of 4
    assert [np.shape(o) for o in four["outputs"]] == [(21, 10, 3), (30, 10, 3)]
    for a, b in zip(four["outputs"], one["outputs"]):  # other shard shapes: equal within float32 rounding
        np.testing.assert_allclose(a, b, rtol=0, atol=SHAPE_ATOL)
        assert np.ptp(a) > 100 * SHAPE_ATOL  # the outputs differ between genomes and samples by far more


def test_bad_input_is_an_error():
    with pytest.raises(ValueError, match="share num_inputs"):
        NEATBatch([neat(10), NEAT(NEATConfig.preset("paper", num_inputs=3, num_outputs=3, pop_size=10))])
    with pytest.raises(TypeError, match="NEAT instances"):
        NEATBatch([])
    batch = NEATBatch([neat(10), neat(12)])
    with pytest.raises(ValueError, match="expected 2 seeds"):
        batch.init([0])
    states = batch.init([0, 1])
    with pytest.raises(ValueError, match="expected 2 arrays"):
        batch.tell(states, [np.zeros(10)])
    with pytest.raises(ValueError, match="leading genome axis"):
        batch.evaluate(lambda nets: jnp.sum(nets.conn_weight), batch.networks(states))
    with pytest.raises(ValueError, match="exactly one of seeds and states"):
        batch.run(outputs, 1)

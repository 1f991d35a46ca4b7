"""One population across processes (jaxneat.distributed with jaxneat.batch): two local processes over gloo,
one CPU device each, evolve two batched runs; their outputs equal the one-process evaluation of the same
states within float32 rounding, their host states are bit-identical to one process's given the same fitness,
and a process fed another fitness stops both with an error naming the generation."""

import json
import os
import pathlib
import subprocess
import sys
import textwrap

import jax.numpy as jnp
import numpy as np
import pytest

from jaxneat import NEAT, NEATConfig, forward_population
from jaxneat.batch import NEATBatch
from jaxneat.distributed import free_port, host_digest, initialize
from rounding import SHAPE_ATOL

ROOT = pathlib.Path(__file__).resolve().parent.parent
GENERATIONS = 4
SIZES = (21, 30)  # 51 genomes: two shards of 26, the second padded with a copy of genome 0

# Both scenarios in one launch of the two processes (each start joins the cluster and compiles once).
WORKER = textwrap.dedent("""
    import json, sys
    import jax, jax.numpy as jnp, numpy as np
    from jaxneat import NEAT, NEATConfig, forward_population
    from jaxneat.batch import NEATBatch
    from jaxneat.distributed import DivergenceError, host_digest, initialize

    coordinator, process_id, out_dir, generations, sizes = sys.argv[1], int(sys.argv[2]), sys.argv[3], \\
        int(sys.argv[4]), json.loads(sys.argv[5])
    initialize(coordinator, 2, process_id)
    x = jnp.asarray(np.random.default_rng(1).uniform(-1, 1, (10, 2)), jnp.float32)
    outputs = lambda nets: forward_population(nets, x)
    score = lambda out: 1 / (1 + np.square(np.asarray(out, np.float64) - 0.3).sum(axis=(1, 2)))
    neats = [NEAT(NEATConfig.preset("paper", num_inputs=2, num_outputs=3, pop_size=size, node_add_prob=0.3,
                                    conn_add_prob=0.4)) for size in sizes]
    batch = NEATBatch(neats)
    result = {"devices": len(batch.devices), "local_shards": batch.local_shards, "outputs": [], "fitness": []}
    states = batch.init([0, 1])
    for _ in range(generations):
        nets = batch.networks(states)
        out = batch.evaluate(outputs, nets)
        result["outputs"].append([o.tolist() for o in out])
        result["fitness"].append([score(o).tolist() for o in out])
        states, _, _, _ = batch.step(states, outputs, score)
    result["digest"] = host_digest(states, result["fitness"][-1]).tolist()

    # The same runs with process 1's fitness off by 1e-9 from generation 2 on: both processes must stop there.
    skewed = lambda generation: lambda out: score(out) + (1e-9 * jax.process_index() if generation >= 2 else 0)
    states = batch.init([0, 1])
    try:
        for generation in range(generations):
            states, _, _, _ = batch.step(states, outputs, skewed(generation))
        result["divergence"] = None
    except DivergenceError as error:
        result["divergence"] = str(error)
    with open(f"{out_dir}/process{process_id}.json", "w") as f:
        json.dump(result, f)
""")


@pytest.fixture(scope="module")
def two_processes(tmp_path_factory):
    """Both processes' results (a dict per process)."""
    out = tmp_path_factory.mktemp("distributed")
    env = {**os.environ, "PYTHONPATH": str(ROOT), "XLA_FLAGS": "--xla_force_host_platform_device_count=1"}
    coordinator = f"127.0.0.1:{free_port()}"
    argv = lambda i: [sys.executable, "-c", WORKER, coordinator, str(i), str(out), str(GENERATIONS),
                      json.dumps(SIZES)]
    processes = [subprocess.Popen(argv(i), env=env, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                  text=True) for i in range(2)]
    for process in processes:
        _, stderr = process.communicate(timeout=300)
        assert process.returncode == 0, stderr
    return [json.loads((out / f"process{i}.json").read_text()) for i in range(2)]


def neats():
    return [NEAT(NEATConfig.preset("paper", num_inputs=2, num_outputs=3, pop_size=size, node_add_prob=0.3,
                                   conn_add_prob=0.4)) for size in SIZES]


def test_a_population_across_two_processes_equals_one_process(two_processes):
    """Each generation's outputs equal one process's (one device, one shard of 51: another program, so
    within float32 rounding); given the same fitness, one process's states end bit-identical (same digest)."""
    first, second = two_processes
    assert first["devices"] == second["devices"] == 2
    assert first["local_shards"] == [0] and second["local_shards"] == [1]
    assert first["outputs"] == second["outputs"] and first["digest"] == second["digest"]  # gathered to both
    x = jnp.asarray(np.random.default_rng(1).uniform(-1, 1, (10, 2)), jnp.float32)
    batch = NEATBatch(neats())
    assert len(batch.devices) == 1 and not batch.multiprocess
    states = batch.init([0, 1])
    for outputs, fitness in zip(first["outputs"], first["fitness"]):
        alone = batch.evaluate(lambda nets: forward_population(nets, x), batch.networks(states))
        for a, b in zip(alone, outputs):
            np.testing.assert_allclose(b, a, rtol=0, atol=SHAPE_ATOL)
            assert np.ptp(a) > 100 * SHAPE_ATOL  # genomes and samples differ by far more than the tolerance
        states, _ = batch.tell(states, [np.asarray(f) for f in fitness])
    assert host_digest(states, first["fitness"][-1]).tolist() == first["digest"]
    assert sum(s.population.hidden_count().sum() for s in states) > 0  # topologies evolved: shards differ


def test_a_process_fed_another_fitness_stops_both_naming_the_generation(two_processes):
    for result in two_processes:
        assert result["divergence"] is not None
        assert result["divergence"].startswith("generation 2: the host state of process(es) [1] differs")


def test_initialize_needs_all_three_arguments_or_none():
    with pytest.raises(ValueError, match="together"):
        initialize("127.0.0.1:1234", 2)
    with pytest.raises(ValueError, match="process_id: expected an integer in 0 .. 1"):
        initialize("127.0.0.1:1234", 2, 2)
    with pytest.raises(ValueError, match="num_processes"):
        initialize("127.0.0.1:1234", 0, 0)

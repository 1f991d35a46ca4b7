"""jaxneat.evaluate (one genome) against the plain-Python evaluator of test_network, on random genomes."""

import dataclasses

import jax
import numpy as np
import pytest

import jaxneat
from jaxneat import NEAT, NEATConfig, evaluate_genome, forward, genome_network
from jaxneat.activations import ACTIVATION_NAMES
from jaxneat.genome import next_pow2
from jaxneat.network import node_depths

from test_network import CASES, random_population, reference_forward


@pytest.mark.parametrize("case", CASES)
def test_one_genome_matches_the_reference_evaluator(case):
    seed, n_in, n_out, bias, n_cap, c_cap, max_hidden = case
    rng = np.random.default_rng(100 + seed)
    pop = random_population(rng, 3, n_in, n_out, bias, n_cap, c_cap, max_hidden)
    x = rng.normal(size=(5, n_in)).astype(np.float32)
    for p in range(pop.size):
        genome = pop.genome(p)
        expected = np.array([reference_forward(pop, p, sample) for sample in x])
        # float32 network against float64 Python: a few float32 roundings per node over a handful of layers.
        np.testing.assert_allclose(evaluate_genome(genome, x), expected, rtol=1e-4, atol=1e-4)
    net = genome_network(genome, activations=range(len(ACTIVATION_NAMES)))  # the last genome, every function
    np.testing.assert_allclose(forward(net, x), expected, rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(forward(net, x[1]), expected[1], rtol=1e-4, atol=1e-4)


def test_a_run_champion_evaluates_as_inside_the_run():
    config = NEATConfig.preset("paper", num_inputs=2, num_outputs=1, pop_size=20)
    neat = NEAT(config)
    x = np.array([[0, 0], [0, 1], [1, 0], [1, 1]], np.float32)

    def fitness(nets):
        return 1.0 - np.abs(np.asarray(jaxneat.forward_population(nets, x))[..., 0] - [0, 1, 1, 0]).mean(axis=1)

    result = neat.run(fitness, 3, reporters=[], seed=0)
    champion = result.best
    out = evaluate_genome(champion, x)
    assert out.shape == (4, 1)
    # The champion's recorded fitness came from forward_population on its population; recomputed from the
    # one-genome network it agrees to float32 rounding of outputs in (0, 1).
    assert abs(float(1.0 - np.abs(np.asarray(out)[:, 0] - [0, 1, 1, 0]).mean()) - champion.fitness) < 1e-6
    # The paper preset's sigmoid output: in (0, 1), which float32 rounds to [0, 1] far from 0.
    assert np.all((np.asarray(out) >= 0) & (np.asarray(out) <= 1))
    # Compiled for every activation function (by name) instead of the genome's own: the same outputs up to
    # float32 rounding (the node values are selected from the functions evaluated, not computed otherwise).
    np.testing.assert_allclose(forward(genome_network(champion, ACTIVATION_NAMES), x), out, rtol=1e-6, atol=1e-7)


def test_bad_arguments_get_clear_errors():
    rng = np.random.default_rng(7)
    pop = random_population(rng, 2, 2, 1, True, 10, 30, 3)
    nets = jaxneat.compile_networks(pop)
    with pytest.raises(TypeError, match="genome: expected a jaxneat.Genome, got Networks"):
        evaluate_genome(nets, np.zeros((3, 2), np.float32))
    with pytest.raises(ValueError, match=r"x has shape \(3, 5\), expected \(batch, 2\)"):
        evaluate_genome(pop.genome(0), np.zeros((3, 5), np.float32))
    genome = pop.genome(0)
    tanh = dataclasses.replace(genome, node_activation=np.full_like(genome.node_activation,
                                                                    ACTIVATION_NAMES.index("tanh")))
    np.testing.assert_array_equal(genome_network(tanh).activations, [ACTIVATION_NAMES.index("tanh")])
    with pytest.raises(ValueError, match="uses activation 'tanh', which is not in activations"):
        genome_network(tanh, activations=["relu"])


def test_a_genome_whose_longest_path_passes_through_outputs_compiles_without_growing(caplog):
    # Dense genomes with 4 outputs that feed each other: depths up to 7 with at most 3 hidden nodes.
    rng = np.random.default_rng(5)
    pop = random_population(rng, 40, 2, 4, True, 12, 64, 3, density=0.9)
    depth = node_depths(pop).max(axis=1)
    assert np.any(depth > pop.hidden_count() + 2)
    x = rng.normal(size=(3, 2)).astype(np.float32)
    with caplog.at_level("WARNING", logger="jaxneat"):
        for p in np.flatnonzero(depth > pop.hidden_count() + 2)[:5]:
            expected = np.array([reference_forward(pop, p, sample) for sample in x])
            np.testing.assert_allclose(forward(genome_network(pop.genome(p)), x), expected, rtol=1e-4, atol=1e-4)
    assert "grown" not in caplog.text


def test_genomes_compiled_at_their_runs_capacities_share_one_shape_and_one_compile():
    rng = np.random.default_rng(11)
    pop = random_population(rng, 6, 2, 1, True, 16, 48, 6)
    counts = [(g.num_nodes, g.num_connections) for g in map(pop.genome, range(pop.size))]
    assert len({(next_pow2(n), next_pow2(c)) for n, c in counts}) > 1  # their own buckets differ
    x = rng.normal(size=(4, 2)).astype(np.float32)
    traces = []

    @jax.jit
    def outputs(net, x):
        traces.append(1)
        return forward(net, x)

    shapes = set()
    for p in range(pop.size):
        net = genome_network(pop.genome(p), ACTIVATION_NAMES, node_capacity=16, conn_capacity=48)
        shapes.add((jax.tree.structure(net), tuple(np.shape(leaf) for leaf in jax.tree.leaves(net))))
        expected = np.array([reference_forward(pop, p, sample) for sample in x])
        np.testing.assert_allclose(outputs(net, x), expected, rtol=1e-4, atol=1e-4)
    assert len(shapes) == 1 and len(traces) == 1
    # A genome larger than the capacities gets the power of two that holds it, as a run's capacities grow.
    largest = pop.genome(int(np.argmax([c for _, c in counts])))
    net = genome_network(largest, ACTIVATION_NAMES, node_capacity=4, conn_capacity=2)
    assert net.node_bias.shape == (next_pow2(largest.num_nodes),)
    assert net.conn_weight.shape == (next_pow2(largest.num_connections),)

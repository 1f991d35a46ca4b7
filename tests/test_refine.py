"""jaxneat.refine: gradient refinement of evolved genomes (masked slots and topology kept, written-back
parameters evaluate to the refined fitness, Baldwinian mode leaves the genomes alone, config errors)."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from jaxneat import NEAT, ConfigError, NEATConfig, compile_networks
from jaxneat.genome import NODE_HIDDEN, NODE_OUTPUT, Population
from jaxneat.network import with_parameters
from jaxneat.recurrent import compile_recurrent, recurrent_state, recurrent_step
from jaxneat.refine import (
    Refinement, gradient_masks, refine, refine_genome, refine_population, regression_refinement, select, weighted_mse,
)

TOPOLOGY = ("node_id", "node_kind", "node_activation", "node_response", "node_valid", "conn_in", "conn_out",
            "conn_enabled", "conn_innovation", "conn_valid")


def _problem():
    rng = np.random.default_rng(0)
    x = rng.uniform(-1, 1, (48, 3)).astype(np.float32)
    y = np.stack([np.tanh(x[:, 0] - 0.5 * x[:, 1]), 0.3 * x[:, 2] * x[:, 0]], 1).astype(np.float32)
    return x, y


def _config(**overrides):
    return NEATConfig.preset("paper", num_inputs=3, num_outputs=2, pop_size=24, activation_default="tanh",
                             activation_options=("tanh",), output_activation="identity", node_add_prob=0.5,
                             conn_add_prob=0.5, bias_init_stdev=0.3, bias_mutate_rate=0.3, bias_mutate_power=0.2,
                             **overrides)


class Fitness:
    def __init__(self, refinement):
        self.refinement = refinement

    def __call__(self, nets):
        return 1.0 / (1.0 + np.asarray(weighted_mse(nets, self.refinement.data), np.float64))


@pytest.fixture(scope="module")
def evolved():
    """A state after a few generations of structural mutation (hidden nodes, disabled genes), its fitness."""
    x, y = _problem()
    refinement = regression_refinement(x, y)
    fitness_fn = Fitness(refinement)
    neat = NEAT(_config(refine_steps=15, refine_learning_rate=0.05, refine_top=2))
    state = neat.run(fitness_fn, 6, reporters=[], seed=3).state
    assert state.population.hidden_count().max() > 0
    assert (state.population.conn_valid & ~state.population.conn_enabled).any()
    return neat, state, fitness_fn(neat.networks(state)), refinement, fitness_fn


def test_select_takes_the_best_of_every_species():
    rng = np.random.default_rng(1)
    species = rng.integers(0, 5, 60)
    fitness = rng.normal(size=60)
    fitness[[3, 17]] = np.nan
    chosen = select(species, fitness, 2)
    expected = []
    for s in np.unique(species):
        members = [i for i in range(60) if species[i] == s]
        members.sort(key=lambda i: -fitness[i] if np.isfinite(fitness[i]) else np.inf)
        expected += members[:2]
    assert chosen.tolist() == sorted(expected)


def test_lamarckian_changes_only_enabled_weights_and_node_biases(evolved):
    neat, state, fitness, refinement, fitness_fn = evolved
    new, new_fitness, info = refine(neat, state, fitness, refinement, fitness_fn)
    old_pop, pop = state.population, new.population
    for name in TOPOLOGY:
        np.testing.assert_array_equal(getattr(pop, name), getattr(old_pop, name), err_msg=name)
    conn_mask, node_mask = gradient_masks(old_pop, True)
    np.testing.assert_array_equal(pop.conn_weight[~conn_mask], old_pop.conn_weight[~conn_mask])
    np.testing.assert_array_equal(pop.node_bias[~node_mask], old_pop.node_bias[~node_mask])
    changed = np.flatnonzero(np.any(pop.conn_weight != old_pop.conn_weight, axis=1))
    assert info["refine_accepted"] > 0 and changed.size == info["refine_accepted"]
    assert np.all(new_fitness[changed] > fitness[changed])
    unchanged = np.setdiff1d(np.arange(pop.size), changed)
    np.testing.assert_array_equal(new_fitness[unchanged], fitness[unchanged])
    assert np.abs(pop.conn_weight).max() <= neat.config.weight_max_value


def test_written_back_genomes_evaluate_to_their_refined_fitness(evolved):
    neat, state, fitness, refinement, fitness_fn = evolved
    new, new_fitness, _ = refine(neat, state, fitness, refinement, fitness_fn)
    rebuilt = fitness_fn(compile_networks(new.population, activations=neat.activations))
    np.testing.assert_allclose(rebuilt, new_fitness, rtol=1e-5)
    chosen = select(state.member_species, fitness, neat.config.refine_top)
    result = refine_population(state.population.take(chosen), neat.config, neat.activations, refinement)
    assert np.all(result["loss_after"] < result["loss_before"])
    best = int(chosen[np.argmax(new_fitness[chosen])])
    genome = refine_genome(neat, state.population.genome(best), refinement, fitness_fn,
                           state.population.node_capacity, state.population.conn_capacity)
    # One genome alone is a program of other shapes than the refined batch: its float32 gradients may be
    # summed in another order (relative error ~1e-6), and 15 Adam steps of size <= 0.05 move each weight by
    # at most about 15 * 0.05 * that relative error in each step's direction -> well below 1e-4.
    np.testing.assert_allclose(genome.conn_weight, new.population.genome(best).conn_weight, rtol=0, atol=1e-4)
    assert genome.fitness == pytest.approx(new_fitness[best], rel=1e-4)


def test_baldwinian_keeps_genomes_and_takes_the_refined_fitness(evolved):
    neat, state, fitness, refinement, fitness_fn = evolved
    baldwin = NEAT(dataclasses.replace(neat.config, refine_mode="baldwinian"))
    state = dataclasses.replace(state, config=baldwin.config)
    new, new_fitness, info = refine(baldwin, state, fitness, refinement, fitness_fn)
    for name, value in state.population.arrays().items():
        np.testing.assert_array_equal(getattr(new.population, name), value, err_msg=name)
    improved = new_fitness > fitness
    assert improved.sum() == info["refine_accepted"] > 0
    np.testing.assert_array_equal(new_fitness[~improved], fitness[~improved])


def test_run_with_refinement_records_it_and_refuses_a_missing_loss(evolved):
    _, evolved_state, _, refinement, fitness_fn = evolved
    neat = NEAT(dataclasses.replace(evolved_state.config, refine_every=2))
    state = dataclasses.replace(evolved_state, config=neat.config)  # generation 6: refined, 7 not, 8 refined
    result = neat.run(fitness_fn, 3, reporters=[], state=state, refinement=refinement)
    assert [("refined" in h) for h in result.history[-3:]] == [True, False, True]
    assert result.history[-3]["refine_accepted"] > 0
    with pytest.raises(ValueError, match="refine_every"):
        neat.run(fitness_fn, 1, reporters=[], seed=0)
    with pytest.raises(ValueError, match="refine_every"):
        NEAT(_config()).run(fitness_fn, 1, reporters=[], seed=0, refinement=refinement)
    state = neat.init(0)
    with pytest.raises(ValueError, match="refine_every"):
        neat.tell(state, np.zeros(state.population.size))


@pytest.mark.parametrize("key, value", [("refine_every", -1), ("refine_steps", 0), ("refine_learning_rate", 0.0),
                                        ("refine_top", 0), ("refine_mode", "darwinian"), ("refine_biases", 1),
                                        ("refine_clip_norm", -1.0)])
def test_bad_refine_keys_are_named(key, value):
    with pytest.raises(ConfigError, match=key):
        _config(**{key: value})


def test_one_genome_refined_with_clipping_follows_optax_clip_then_adam(evolved):
    """refine_genome with refine_clip_norm against the same steps written out with optax on the genome's own
    network (a plain Python loop: another program, so float32 rounding apart)."""
    neat, state, fitness, refinement, _ = evolved
    genome = state.population.genome(int(np.argmax(fitness)))
    clipped = NEAT(dataclasses.replace(neat.config, refine_clip_norm=0.02))
    refined = refine_genome(clipped, genome, refinement, min_batch=1)
    population = Population.from_genomes([genome])
    nets = compile_networks(population, activations=neat.activations)
    conn, node = (jnp.asarray(mask) for mask in gradient_masks(population, True))
    params = (nets.conn_weight, nets.node_bias)
    optimizer = optax.chain(optax.clip_by_global_norm(0.02), optax.adam(neat.config.refine_learning_rate))
    opt_state = optimizer.init(params)
    loss = lambda q: jnp.sum(weighted_mse(with_parameters(nets, *q), refinement.data))  # noqa: E731
    for _ in range(neat.config.refine_steps):
        w, b = jax.grad(loss)(params)
        assert float(optax.tree.norm((w * conn, b * node))) > 0.02  # the clipping acts in every step
        updates, opt_state = optimizer.update((w * conn, b * node), opt_state, params)
        params = optax.apply_updates(params, updates)
    n, c = genome.num_nodes, genome.num_connections
    np.testing.assert_allclose(refined.conn_weight, np.asarray(params[0])[0, :c], rtol=0, atol=1e-5)
    np.testing.assert_allclose(refined.node_bias, np.asarray(params[1])[0, :n], rtol=0, atol=1e-5)
    unclipped = refine_genome(neat, genome, refinement, min_batch=1)
    assert np.abs(unclipped.conn_weight - refined.conn_weight).max() > 1e-3


def sequence_loss(nets, data):
    """Per-genome squared error of a recurrent net stepped through x (T, S, I) against y (T, S, O)."""
    x, y = data

    def step(state, inputs_and_targets):
        inputs, targets = inputs_and_targets
        state, out = recurrent_step(nets, state, inputs)
        return state, jnp.sum(jnp.square(out - targets), axis=(-2, -1))

    return jnp.sum(jax.lax.scan(step, recurrent_state(nets, x.shape[1:2]), (x, y))[1], axis=0)


def test_a_recurrent_genome_is_refined_through_its_steps():
    """refine_genome on a recurrent config: the genome is compiled as RecurrentNetworks, the loss through three
    steps falls, the topology stays."""
    rng = np.random.default_rng(4)
    x = rng.uniform(-1, 1, (3, 16, 3)).astype(np.float32)
    y = np.tanh(np.cumsum(x[..., :2], axis=0)).astype(np.float32)
    neat = NEAT(_config(feed_forward=False, refine_steps=20, refine_learning_rate=0.05))
    genome = neat.init(1).population.genome(0)
    refinement = Refinement(sequence_loss, (jnp.asarray(x), jnp.asarray(y)))
    population = Population.from_genomes([genome])
    before = float(sequence_loss(compile_recurrent(population, neat.activations), refinement.data)[0])
    refined = refine_genome(neat, genome, refinement, min_batch=1)
    after = float(sequence_loss(compile_recurrent(Population.from_genomes([refined]), neat.activations),
                                refinement.data)[0])
    assert after < 0.9 * before
    for name in ("node_id", "node_kind", "conn_in", "conn_out", "conn_enabled", "conn_innovation"):
        np.testing.assert_array_equal(getattr(refined, name), getattr(genome, name), err_msg=name)


def test_masks_cover_hidden_and_output_nodes_only(evolved):
    _, state, *_ = evolved
    conn, node = gradient_masks(state.population, True)
    kinds = state.population.node_kind[node]
    assert set(np.unique(kinds)) <= {NODE_HIDDEN, NODE_OUTPUT}
    assert not gradient_masks(state.population, False)[1].any()
    np.testing.assert_array_equal(conn, state.population.conn_valid & state.population.conn_enabled)

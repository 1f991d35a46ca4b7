"""The NEAT loop: determinism, bad input, the run API, one compilation per run,
batched runs, and XOR solved for fixed seeds."""

import dataclasses
import io

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxneat import (
    NEAT, Checkpointer, CompleteExtinctionError, NEATConfig, Population, StdOutReporter, compile_networks,
    concatenate, forward, forward_population, load_checkpoint, load_genome, save_genome, validate,
)
from rounding import SHAPE_ATOL

XOR_X = jnp.array([[0, 0], [0, 1], [1, 0], [1, 1]], jnp.float32)
XOR_Y = np.array([0, 1, 1, 0], np.float32)


@jax.jit
def xor_outputs(nets):
    return forward_population(nets, XOR_X)[..., 0]


def paper_fitness(nets):
    """The NEAT paper's XOR fitness (4 - sum |output - target|)^2."""
    out = np.asarray(xor_outputs(nets), np.float64)
    return (4 - np.abs(out - XOR_Y).sum(axis=1)) ** 2


def host_fitness(state):
    """A deterministic fitness of the genomes themselves (fast, no device): rewards structure and weights."""
    pop = state.population
    return 1 + np.cos(np.where(pop.conn_valid, pop.conn_weight, 0).sum(axis=1)) + 0.3 * pop.hidden_count()


def config(**overrides):
    """Small populations with frequent structural mutations, for the host-only tests."""
    return NEATConfig.preset("paper", num_inputs=2, num_outputs=1,
                             **{"pop_size": 60, "node_add_prob": 0.2, "conn_add_prob": 0.3, **overrides})


# Every test that evaluates networks uses the paper preset's population of 150, so they share compiled shapes.
PAPER = NEATConfig.preset("paper", num_inputs=2, num_outputs=1)


def evolve(neat, state, generations):
    for _ in range(generations):
        state, _ = neat.tell(state, host_fitness(state))
    return state


def without_timings(history):
    return [{k: v for k, v in info.items() if not k.endswith("_seconds")} for info in history]


def assert_same_state(a, b):
    for x, y in zip(a.population.arrays().values(), b.population.arrays().values()):
        assert x.dtype == y.dtype and np.array_equal(x, y)
    for x, y in zip(a.species.representatives.arrays().values(), b.species.representatives.arrays().values()):
        assert np.array_equal(x, y)
    assert np.array_equal(a.member_species, b.member_species)
    for name in ("ids", "created", "last_improved", "best_fitness"):
        assert np.array_equal(getattr(a.species, name), getattr(b.species, name))
    assert a.species.next_id == b.species.next_id and a.innovation == b.innovation
    assert a.rng_state == b.rng_state and a.generation == b.generation
    assert a.compatibility_threshold == b.compatibility_threshold and a.best_genome == b.best_genome
    assert without_timings(a.history) == without_timings(b.history)


def test_same_seed_same_run_and_other_seed_differs():
    neat = NEAT(config())
    a, b = evolve(neat, neat.init(5), 10), evolve(neat, neat.init(5), 10)
    assert_same_state(a, b)
    validate(a.population)
    c = evolve(neat, neat.init(6), 10)
    assert not np.array_equal(a.population.conn_weight, c.population.conn_weight)


def test_tell_does_not_modify_its_input_state():
    neat = NEAT(config())
    state = evolve(neat, neat.init(1), 3)
    copy = dataclasses.replace(state, population=state.population.copy())
    fitness = host_fitness(state)
    first, _ = neat.tell(state, fitness)
    assert_same_state(state, copy)
    second, _ = neat.tell(state, fitness)
    assert_same_state(first, second)


def test_fitness_of_wrong_shape_or_dtype_is_an_error():
    neat = NEAT(config())
    state = neat.init(0)
    with pytest.raises(ValueError, match="fitness: expected shape \\(60,\\)"):
        neat.tell(state, np.zeros(59))
    with pytest.raises(ValueError, match="fitness: expected shape"):
        neat.tell(state, np.zeros((60, 1)))
    for bad in (np.zeros(60, bool), np.zeros(60, complex), np.array(["1"] * 60), np.array([None] * 60)):
        with pytest.raises(TypeError, match="fitness: expected a real-valued"):
            neat.tell(state, bad)
    neat.tell(state, np.arange(60))  # integers are fine
    other = NEAT(config(pop_size=61))
    with pytest.raises(ValueError, match="state: this state was created with a different config"):
        other.tell(state, np.zeros(60))


def test_non_finite_fitness_counts_as_worst_and_is_reported():
    neat = NEAT(config())
    state = neat.init(0)
    fitness = np.linspace(0, 1, 60)
    fitness[[59, 3]] = [np.nan, np.inf]
    nxt, info = neat.tell(state, fitness)
    assert info["nonfinite_fitness"] == 2
    assert info["best_fitness"] == fitness[58] and nxt.best_genome.fitness == fitness[58]
    assert nxt.best_genome == state.population.genome(58, fitness=fitness[58])
    stream = io.StringIO()
    StdOutReporter(stream=stream).generation(neat, nxt, info)
    assert "2 non-finite fitness treated as worst" in stream.getvalue()


def test_complete_extinction_raises_or_resets():
    flat = np.ones(60)
    # compatibility_threshold 3.0: few new species form after the first generations, so all soon stagnate.
    neat = NEAT(config(species_elitism=0, max_stagnation=1, compatibility_threshold=3.0))
    state = neat.init(0)
    with pytest.raises(CompleteExtinctionError, match="every species stagnated"):
        for _ in range(10):  # new species appear for a while; with a flat fitness all of them stagnate
            state, _ = neat.tell(state, flat)
    neat = NEAT(config(species_elitism=0, max_stagnation=1, reset_on_extinction=True, compatibility_threshold=3.0))
    state, info = neat.init(0), {"extinctions": 0}
    for _ in range(10):
        state, info = neat.tell(state, flat)
        if info["extinctions"]:
            break
    assert info["extinctions"] == 1 and state.population.hidden_count().max() == 0
    validate(state.population)


def test_run_api_reporter_and_threshold(capsys, tmp_path):
    neat = NEAT(PAPER)
    result = neat.run(paper_fitness, 3, seed=1, reporters=[StdOutReporter(), Checkpointer(tmp_path / "c.npz", 2)])
    lines = capsys.readouterr().out.splitlines()
    assert [line.split("|")[0].strip() for line in lines[:3]] == ["gen    0", "gen    1", "gen    2"]
    assert "eval" in lines[0] and "repro" in lines[0] and lines[3].startswith("best genome:")
    assert len(result.history) == 3 and result.state.generation == 3 and not result.solved
    assert result.best.fitness == max(info["best_fitness"] for info in result.history)
    assert all(info["eval_seconds"] > 0 for info in result.history)
    assert_same_state(load_checkpoint(tmp_path / "c.npz"), result.state)  # the Checkpointer's last save
    # The best genome, through JSON, evaluates to its recorded fitness.
    save_genome(tmp_path / "best.json", result.best)
    best = load_genome(tmp_path / "best.json")
    assert best == result.best
    assert paper_fitness(compile_networks(Population.from_genomes([best])))[0] == pytest.approx(best.fitness,
                                                                                             rel=1e-5)
    quiet = neat.run(paper_fitness, 3, fitness_threshold=0.0, reporters=[], seed=1)
    assert capsys.readouterr().out == "" and quiet.solved and len(quiet.history) == 1
    with pytest.raises(ValueError, match="best: no generation"):
        neat.best(neat.init(0))


def test_a_users_fitness_compiles_once_per_run_and_never_in_a_second_run():
    """With the default capacities the networks keep their shapes while the topology grows deep: a user's
    jitted fitness, through forward_population or jax.vmap(forward), compiles once per run (once more per
    growth, which info counts) and not at all in a second run of the same config in the same process."""
    traces = {"forward_population": 0, "vmap(forward)": 0}

    @jax.jit  # functions of their own, so compiles by other tests do not count
    def by_population(nets):
        traces["forward_population"] += 1
        return jnp.sum(forward_population(nets, XOR_X), axis=(1, 2))

    @jax.jit
    def by_vmap(nets):
        traces["vmap(forward)"] += 1
        return jnp.sum(jax.vmap(forward, in_axes=(0, None))(nets, XOR_X), axis=(1, 2))

    neat = NEAT(config(node_add_prob=0.1, conn_add_prob=0.2))
    runs = []
    for seed in (0, 0):
        before, depths, grown = dict(traces), [], 0
        state = neat.init(seed)
        for _ in range(60):
            nets = neat.networks(state)
            fitness = np.asarray(by_population(nets))
            np.testing.assert_allclose(by_vmap(nets), fitness, rtol=1e-5, atol=1e-5)
            depths.append(int(np.max(nets.depth)))
            state, info = neat.tell(state, fitness - fitness.min(), networks_grown=neat.networks_grown(state, nets))
            grown += info["grown_nodes"] + info["grown_conns"] + info["networks_grown"]
        runs.append(({k: traces[k] - before[k] for k in traces}, depths, grown))
    (first, depths, grown), (second, _, _) = runs
    assert depths[0] == 1 and max(depths) >= 6  # the topology did grow deep
    assert first["forward_population"] == first["vmap(forward)"] == 1 + grown <= 2
    assert second == {"forward_population": 0, "vmap(forward)": 0}


def test_batched_runs_match_runs_alone():
    """Two runs evaluated in one call (padded to common capacities) get their own outputs (within float32
    rounding: the combined population is a program of other shapes)."""
    neat = NEAT(config(pop_size=75))
    states = [evolve(neat, neat.init(0), 6), evolve(neat, neat.init(1), 9)]
    alone = [np.asarray(xor_outputs(compile_networks(s.population))) for s in states]
    together = np.asarray(xor_outputs(compile_networks(concatenate([s.population for s in states]))))
    np.testing.assert_allclose(np.concatenate(alone), together, rtol=0, atol=SHAPE_ATOL)
    assert not np.allclose(alone[0], alone[1], atol=100 * SHAPE_ATOL)  # the runs' outputs differ


@pytest.mark.parametrize("seed", [0, 1])
def test_xor_solved_within_a_small_budget(seed):
    """Paper preset, paper criterion: every output on the right side of 0.5."""
    neat = NEAT(PAPER)
    state = neat.init(seed)
    for generation in range(150):
        nets = neat.networks(state)
        out = np.asarray(xor_outputs(nets))
        if np.any(np.all((out > 0.5) == (XOR_Y > 0.5), axis=1)):
            return
        state, _ = neat.tell(state, (4 - np.abs(out - XOR_Y).sum(axis=1)) ** 2)
    pytest.fail(f"seed {seed}: XOR not solved in 150 generations")


def test_a_stagnant_population_is_refocused_on_two_champions():
    """population_stagnation = 3: a fitness that never beats generation 0's best refocuses the population at
    generations 3, 6 and 9; each child of a refocused generation carries every gene of one of the two best
    species' champions (mutations only add genes). Off by default."""
    neat = NEAT(config(population_stagnation=3))
    state, refocused = neat.init(1), []
    for generation in range(10):
        fitness = host_fitness(state) * (1.0 if generation == 0 else 0.1)
        pop, member = state.population, state.member_species
        state, info = neat.tell(state, fitness)
        assert info["generations_since_record"] == generation % 3
        assert info["refocused"] == int(generation > 0 and generation % 3 == 0)
        if info["refocused"]:
            refocused.append(generation)
            best = np.full(member.max() + 1, -np.inf)
            np.maximum.at(best, member, fitness)
            top = np.argsort(-best, kind="stable")[:2]
            champions = [int(np.flatnonzero(member == s)[np.argmax(fitness[member == s])]) for s in top]
            genes = [set(pop.conn_innovation[g][pop.conn_valid[g]].tolist()) for g in champions]
            nxt = state.population
            for child in range(nxt.size):
                own = set(nxt.conn_innovation[child][nxt.conn_valid[child]].tolist())
                assert any(g <= own for g in genes)
    assert refocused == [3, 6, 9]
    plain = NEAT(config())
    state = plain.init(1)
    for generation in range(8):
        state, info = plain.tell(state, host_fitness(state) * (1.0 if generation == 0 else 0.1))
        assert info["refocused"] == 0 and info["generations_since_record"] == generation

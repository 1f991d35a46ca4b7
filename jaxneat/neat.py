"""The NEAT loop (Stanley & Miikkulainen 2002): ``init`` / ``networks`` / ``tell`` / ``run``.

Config and state are separate (as in evosax): ``NEAT(config)`` holds the static config, ``NEATState`` the
whole evolution state, including its random generator state, so ``tell`` is a pure function of
``(state, fitness)``: the same state and fitness always give the same next state, and several independent
runs can be stepped in lockstep (evaluate their populations together, ``tell`` each its slice).

One generation: the host compiles ``state.population`` into device arrays (``networks``), the user's fitness
function evaluates them all in one call, and ``tell`` runs stagnation, fitness sharing, offspring allocation,
crossover, mutation and speciation of the new population on the host (NumPy).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from typing import Any

import jax.numpy as jnp
import numpy as np

from jaxneat import refine, stagnation
from jaxneat.activations import activation_index
from jaxneat.config import NEATConfig
from jaxneat.genome import NODE_OUTPUT, Genome, Population, minimal_population
from jaxneat.innovation import InnovationRecord
from jaxneat.mutation import sample_initial
from jaxneat.network_build import Networks, compile_networks, reserved_sizes
from jaxneat.recurrent import RecurrentNetworks, compile_recurrent
from jaxneat.report import StdOutReporter
from jaxneat.reproduction import Fitness, adjusted_fitness, allocate_offspring, neat_python_offspring, reproduce
from jaxneat.species import SpeciesSet, speciate, species_champions
from jaxneat.state import NEATState


class CompleteExtinctionError(RuntimeError):
    """Every species stagnated (possible only with ``species_elitism = 0``) and ``reset_on_extinction`` is off."""


@dataclasses.dataclass(frozen=True)
class RunResult:
    best: Genome | None
    state: NEATState
    history: tuple[dict, ...]
    solved: bool  # the fitness threshold was reached


def _generator(state: dict) -> np.random.Generator:
    rng = np.random.Generator(np.random.PCG64())
    rng.bit_generator.state = state
    return rng


class NEAT:
    """NEAT for a fixed config: ``state = neat.init(seed)``, then ``state, info = neat.tell(state, fitness)``."""

    def __init__(self, config: NEATConfig):
        if not isinstance(config, NEATConfig):
            raise TypeError(f"config: expected a NEATConfig, got {type(config).__name__}")
        self.config = config
        options = {config.activation_default, *config.activation_options}
        if config.output_activation is not None:
            options.add(config.output_activation)
        self.activations = tuple(sorted(activation_index(a) for a in options))

    def init(self, seed: int) -> NEATState:
        """The initial population of minimal fully connected genomes with random weights, speciated."""
        c = self.config
        rng = np.random.Generator(np.random.PCG64(seed))
        pop = self._minimal_genomes(rng, c.pop_size)
        record = InnovationRecord.from_population(pop, next_node_id=c.num_fixed_nodes)
        member, species = speciate(pop, SpeciesSet.empty(pop), c.compatibility_threshold, c, rng, 0)
        return NEATState(c, 0, pop, member, species, record, c.compatibility_threshold,
                         rng.bit_generator.state, None, ())

    def _minimal_genomes(self, rng: np.random.Generator, size: int) -> Population:
        c = self.config
        n_conns = c.num_initial_conns
        pop = minimal_population(size, c.num_inputs, c.num_outputs, c.bias_node, c.node_capacity,
                                 c.conn_capacity)
        outputs = pop.node_kind == NODE_OUTPUT
        pop.node_activation[:, :c.num_fixed_nodes] = activation_index("identity")
        pop.node_activation[outputs] = activation_index(c.output_activation or c.activation_default)
        pop.node_bias[outputs] = sample_initial(c, "bias", rng, int(outputs.sum()))
        pop.node_response[outputs] = sample_initial(c, "response", rng, int(outputs.sum()))
        pop.conn_weight[:, :n_conns] = sample_initial(c, "weight", rng, (size, n_conns))
        return pop

    @property
    def depth_capacity(self) -> int | None:
        """The config's ``depth_capacity`` (None: automatic)."""
        return self.config.depth_capacity or None

    def networks(self, state: NEATState) -> Networks | RecurrentNetworks:
        """The device pytree of every genome's evaluation arrays (``jaxneat.network.compile_networks``; for a
        recurrent config ``jaxneat.recurrent.compile_recurrent``, evaluated with ``recurrent_step``). Its
        shapes depend only on the config (and on capacities grown by mutations, ``info["grown_nodes"]``,
        ``info["grown_conns"]``), so a jitted fitness compiles once per run, and once per process for
        repeated runs of one config."""
        if not self.config.feed_forward:
            return compile_recurrent(state.population, activations=self.activations)
        return compile_networks(state.population, activations=self.activations,
                                depth_capacity=self.depth_capacity)

    def networks_grown(self, state: NEATState, nets: Networks | RecurrentNetworks) -> bool:
        """Whether ``nets`` (of ``state``) outgrew the list sizes reserved for its capacities (recurrent networks
        have no lists: their shapes are the capacities)."""
        if isinstance(nets, RecurrentNetworks):
            return False
        return nets.sizes != reserved_sizes(state.population, self.depth_capacity)

    def generation_key(self, state: NEATState):
        """The JAX PRNG key of ``state``'s generation (a raw uint32 (2,) key, as ``jax.random.PRNGKey`` gives),
        for a fitness with randomness (environment episodes): a function of the run's random stream, fixed
        by its seed, and of ``state.generation`` alone, so the same seed gives the same keys, every generation
        a new one, and a resumed run (``load_checkpoint``) the keys it would have had. It does not advance the
        state's generator, so evolution is the same whether or not it is used."""
        stream = int(state.rng_state["state"]["inc"])  # the PCG64 stream increment: constant over a run
        words = np.random.SeedSequence(entropy=stream, spawn_key=(state.generation,)).generate_state(2, np.uint32)
        return jnp.asarray(words, jnp.uint32)

    def best(self, state: NEATState) -> Genome:
        """The best genome of all evaluated generations (its ``fitness`` set)."""
        if state.best_genome is None:
            raise ValueError("best: no generation has been evaluated yet (call tell first)")
        return state.best_genome

    def tell(self, state: NEATState, fitness, eval_seconds: float | None = None,
             refine_info: dict | None = None, networks_grown: bool | None = None) -> tuple[NEATState, dict]:
        """Give the fitness (P,) of ``state.population`` (maximised) and get the next generation.

        NaN or infinite fitness counts as the worst and is reported in ``info["nonfinite_fitness"]``; a
        fitness of the wrong length or dtype raises an error. ``refine_info``: what ``jaxneat.refine.refine``
        returned for this generation (required when the config's ``refine_every`` makes it due; merged into
        ``info``). ``networks_grown``: whether the networks the fitness came from outgrew their reserved list
        sizes (``networks_grown(state, nets)``; a new compile), reported as ``info["networks_grown"]`` (1 or 0;
        None when not given).
        """
        start = time.perf_counter()
        c = self.config
        if state.config is not c and state.config != c:
            raise ValueError("state: this state was created with a different config")
        if refine_info is None and c.refine_due(state.generation):
            raise ValueError(f"refine_every: generation {state.generation} is due for gradient refinement "
                             f"(refine_every = {c.refine_every}); pass NEAT.run a refinement, or call "
                             "jaxneat.refine.refine before tell and give its info as refine_info")
        pop = state.population
        fitness = Fitness.clean(check_fitness(fitness, pop.size))
        rng = _generator(state.rng_state)
        counts: dict[str, int] = {}
        generation = state.generation

        species, stagnant, _ = stagnation.update(state.species, fitness.value, state.member_species,
                                                  generation, c)
        member = state.member_species
        if c.species_representative == "champion":
            champions = species_champions(fitness.score, member, species.count)
            species = dataclasses.replace(species, representatives=pop.take(champions))
        score = fitness.score
        champion = int(np.argmax(score))
        since = stagnation.generations_since_record(
            float(score[champion]) if fitness.finite.any() else None,
            None if state.best_genome is None else state.best_genome.fitness,
            state.history[-1].get("generations_since_record", 0) if state.history else 0)
        refocused = 0 < c.population_stagnation <= since
        offspring = None  # every species stagnated: extinction
        if refocused:
            since = 0
            offspring = stagnation.refocused_offspring(fitness.value, member, species.count, c.pop_size)
            species = dataclasses.replace(species, last_improved=np.where(offspring > 0, generation,
                                                                          species.last_improved))
            # children of the two champions alone, no mating with other species
            mating, parents = c.replace(interspecies_mating_rate=0.0), 1
        elif not stagnant.all():
            if c.offspring_allocation == "neat-python":
                offspring = neat_python_offspring(fitness, member, species.count, ~stagnant, c.pop_size,
                                                  max(c.min_species_size, c.elitism))
            else:
                shares = np.bincount(member, adjusted_fitness(fitness, member, species.count, c), species.count)
                sizes = np.bincount(member, minlength=species.count)
                offspring = allocate_offspring(shares, sizes, ~stagnant, c.pop_size)
            mating, parents = c, None
        if offspring is not None:
            next_pop, record = reproduce(pop, fitness, member, offspring, mating, rng, state.innovation, counts,
                                         max_parents=parents)
            surviving = species.take(np.flatnonzero(offspring > 0))
        elif not c.reset_on_extinction:
            raise CompleteExtinctionError(
                f"generation {generation}: every species stagnated for max_stagnation = "
                f"{c.max_stagnation} generations (species_elitism = 0, reset_on_extinction = false)")
        else:
            next_pop, record = self._minimal_genomes(rng, c.pop_size), state.innovation
            next_pop = next_pop.with_capacity(max(next_pop.node_capacity, pop.node_capacity),
                                              max(next_pop.conn_capacity, pop.conn_capacity))
            surviving = SpeciesSet.empty(next_pop)
            counts["extinctions"] = 1
        threshold = state.compatibility_threshold
        next_member, next_species = speciate(next_pop, surviving, threshold, c, rng, generation + 1)
        if c.target_num_species:
            step = c.compatibility_threshold_step * np.sign(next_species.count - c.target_num_species)
            threshold = max(c.compatibility_threshold_min, threshold + step)

        hidden, enabled = pop.hidden_count(), pop.enabled_count()
        best = state.best_genome
        if fitness.finite[champion] and (best is None or fitness.value[champion] > best.fitness):
            best = pop.genome(champion, fitness=float(fitness.value[champion]))
        info = {
            "generation": generation,
            "best_fitness": float(score[champion]) if fitness.finite.any() else float("nan"),
            "mean_fitness": float(fitness.value[fitness.finite].mean()) if fitness.finite.any() else float("nan"),
            "nonfinite_fitness": int(np.sum(~fitness.finite)),
            "num_species": int(species.count),
            "stagnant_species": int(stagnant.sum()),
            "generations_since_record": since,
            "refocused": int(refocused),
            "mean_hidden_nodes": float(hidden.mean()),
            "mean_enabled_connections": float(enabled.mean()),
            "best_hidden_nodes": int(hidden[champion]),
            "best_enabled_connections": int(enabled[champion]),
            "node_capacity": int(next_pop.node_capacity),
            "conn_capacity": int(next_pop.conn_capacity),
            "grown_nodes": counts.get("grown_nodes", 0),
            "grown_conns": counts.get("grown_conns", 0),
            "refused": counts.get("refused", 0),
            "networks_grown": None if networks_grown is None else int(networks_grown),
            "nodes_added": counts.get("node_added", 0),
            "conns_added": counts.get("conn_added", 0),
            "nodes_deleted": counts.get("node_deleted", 0),
            "conns_deleted": counts.get("conn_deleted", 0),
            "conn_add_no_pair": counts.get("conn_add_no_pair", 0),
            "conn_add_rejected": counts.get("conn_add_rejected", 0),
            "crossover_cycles": counts.get("crossover_cycles", 0),
            "interspecies": counts.get("interspecies", 0),
            "extinctions": counts.get("extinctions", 0),
            "compatibility_threshold": float(threshold),
            "eval_seconds": eval_seconds,
            "reproduction_seconds": time.perf_counter() - start,
            **(refine_info or {}),
        }
        next_state = NEATState(c, generation + 1, next_pop, next_member, next_species, record, float(threshold),
                               rng.bit_generator.state, best, state.history + (info,))
        return next_state, info

    def run(self, fitness_fn: Callable[[Any], Any], generations: int, fitness_threshold: float | None = None,
            reporters: Sequence | None = None, *, seed: int = 0, state: NEATState | None = None,
            refinement=None, with_key: bool = False) -> RunResult:
        """Evolve for up to ``generations`` generations from ``init(seed)`` (or from ``state``).

        ``fitness_fn(nets)`` gets the compiled networks of the whole population and returns a (P,) array; with
        ``with_key=True`` it is called as ``fitness_fn(nets, key)`` with the generation's PRNG key
        (``generation_key``: reproducible from the seed, new every generation, the same after a resume), e.g.
        for ``jaxneat.envs.evaluate_episodes``.
        Stops early once the best fitness of a generation reaches ``fitness_threshold``. ``reporters``
        default to one ``StdOutReporter``; pass ``[]`` for silence. ``refinement``: a
        ``jaxneat.refine.Refinement`` (the differentiable loss), required exactly when the config's
        ``refine_every`` > 0; the due generations are refined after evaluation (``jaxneat.refine.refine``).
        """
        if (refinement is None) != (self.config.refine_every == 0):
            raise ValueError("refine_every: " + ("> 0 needs a refinement (NEAT.run(..., refinement=...))"
                                                 if refinement is None else
                                                 "is 0 (off), but a refinement was given"))
        state = self.init(seed) if state is None else state
        reporters = [StdOutReporter()] if reporters is None else list(reporters)
        for reporter in reporters:
            reporter.start(self, state)
        solved = False
        for _ in range(generations):
            start = time.perf_counter()
            nets = self.networks(state)
            if with_key:
                key = self.generation_key(state)
                evaluate = lambda nets, key=key: fitness_fn(nets, key)  # refinement re-scores with this key too
            else:
                evaluate = fitness_fn
            fitness = np.asarray(evaluate(nets))
            eval_seconds = time.perf_counter() - start
            refine_info = None
            if self.config.refine_due(state.generation):
                state, fitness, refine_info = refine.refine(self, state, fitness, refinement, evaluate, nets)
            grown = self.networks_grown(state, nets)
            state, info = self.tell(state, fitness, eval_seconds=eval_seconds, refine_info=refine_info,
                                    networks_grown=grown)
            for reporter in reporters:
                reporter.generation(self, state, info)
            if fitness_threshold is not None and info["best_fitness"] >= fitness_threshold:
                solved = True
                break
        result = RunResult(state.best_genome, state, state.history, solved)
        for reporter in reporters:
            reporter.end(self, result)
        return result


def check_fitness(fitness, size: int) -> np.ndarray:
    """The fitness as a float64 (P,) array; errors for a wrong shape or a non-numeric dtype."""
    array = np.asarray(fitness)
    if array.dtype == np.bool_ or not (np.issubdtype(array.dtype, np.floating)
                                       or np.issubdtype(array.dtype, np.integer)):
        raise TypeError(f"fitness: expected a real-valued (float or int) array, got dtype {array.dtype}")
    if array.shape != (size,):
        raise ValueError(f"fitness: expected shape ({size},) (one value per genome), got {array.shape}")
    return array.astype(np.float64)

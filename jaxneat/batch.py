"""Batched independent NEAT runs: many runs advance in lockstep, evaluated together in one call.

Several runs (different population sizes, seeds or configs that share the genome layout: the same inputs,
outputs and bias node) each keep their own ``NEATState`` and reproduce on the host on their own (``NEAT.tell``,
unchanged), while the genomes of all runs are evaluated in ONE jitted call per generation:

1. host: the populations are stacked along the genome axis (``jaxneat.genome.concatenate``, padded to the
   largest node and connection capacity), padded with copies of the first genome to a multiple of the
   device count D, and cut into D equal shards, each compiled by ``compile_networks`` to the same static
   sizes (the list sizes reserved for the shard size and capacities; should a shard outgrow them, every
   shard is compiled to the largest);
2. device: the shards are one ``Networks`` whose genome axis is sharded over a 1-D ``jax.sharding.Mesh``
   (``NamedSharding``, axis "genomes"), and ``jax.shard_map`` runs the user's fitness function on every
   device's own shard (each shard's list entries index only its own genomes, so no device reads another's);
3. host: the outputs (D * shard, ...) are cut back into the runs' slices, scored (``score_fn``, NumPy) and
   given to each run's ``tell``.

The devices may be several processes' (``jax.devices()`` after ``jaxneat.distributed.initialize``): then
each process compiles and evaluates only its own devices' shards, the outputs are all-gathered to every
process, every process runs every run's ``tell`` (the host side replicated, deterministically), and ``step``
checks after each generation that all processes hold the same states (``jaxneat.distributed``).

A genome's network outputs do not depend on which genomes it is compiled with, so with the fitness finished
on the host a batched run gives exactly the same states as the same run alone with the same seed, and the
sharded call the same outputs as one device. The evaluator is jitted once per array shape (per function):
the combined population size is fixed and the shapes follow the capacities (reserved at init), so a sweep
compiles once, plus once per capacity growth, not per run, seed or generation.

    batch = NEATBatch([NEAT(config_50), NEAT(config_100)] * 10)   # one NEAT per run
    states = batch.init(seeds=range(20))
    states, infos, nets, timing = batch.step(states, device_fn, score_fn)
    # device_fn(nets) -> outputs with a leading genome axis (traceable), score_fn(outputs) -> (P,) on the host
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental import multihost_utils
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from jaxneat.distributed import check_agreement, host_digest, spans_processes
from jaxneat.genome import Population, concatenate
from jaxneat.neat import NEAT
from jaxneat.state import NEATState
from jaxneat.network_build import ListSizes, Networks, compile_networks, default_depth_capacity, list_capacities

AXIS = "genomes"


class BatchNetworks(NamedTuple):
    """The compiled genomes of every run: ``nets`` (the sharded device arrays, D * shard genomes) and the run
    slices ``offsets`` (R + 1,) into its genome axis."""

    nets: Networks
    offsets: np.ndarray


class NEATBatch:
    """R independent NEAT runs (one ``NEAT`` per run; the same object may serve several runs) evaluated
    together. ``devices`` default to ``jax.devices()``: the genome axis is sharded over all of them."""

    def __init__(self, neats: Sequence[NEAT], devices: Sequence | None = None):
        self.neats = tuple(neats)
        if not self.neats or not all(isinstance(n, NEAT) for n in self.neats):
            raise TypeError("neats: expected a non-empty sequence of NEAT instances")
        layouts = {(n.config.num_inputs, n.config.num_outputs, n.config.bias_node) for n in self.neats}
        if len(layouts) != 1:
            raise ValueError(f"neats: every run must share num_inputs, num_outputs and bias_node; got "
                             f"{sorted(layouts)}")
        self.activations = tuple(sorted({a for n in self.neats for a in n.activations}))
        depths = {n.depth_capacity for n in self.neats}
        self.depth_capacity = None if depths == {None} else max(d or 0 for d in depths) or None
        self.devices = tuple(jax.devices() if devices is None else devices)
        self.mesh = Mesh(np.array(self.devices), (AXIS,))
        self.sharding = NamedSharding(self.mesh, PartitionSpec(AXIS))
        self.multiprocess = spans_processes(self.devices)  # some devices are other processes'
        # The shards (indices into devices) this process compiles and evaluates: those of its own devices.
        self.local_shards = [d for d, device in enumerate(self.devices) if device.process_index == jax.process_index()]
        self._evaluators: dict[Callable, Callable] = {}

    @property
    def size(self) -> int:
        """R, the number of runs."""
        return len(self.neats)

    def init(self, seeds: Sequence[int]) -> tuple[NEATState, ...]:
        """The initial state of every run: ``neats[i].init(seeds[i])``."""
        seeds = list(seeds)
        if len(seeds) != self.size:
            raise ValueError(f"seeds: expected {self.size} seeds (one per run), got {len(seeds)}")
        return tuple(neat.init(int(seed)) for neat, seed in zip(self.neats, seeds))

    def networks(self, states: Sequence[NEATState]) -> BatchNetworks:
        """Compile every run's population into one sharded ``Networks`` (module docstring, step 1). Across
        processes each compiles only the shards of its own devices, and the list sizes are agreed on by a
        gather of every shard's (tiny)."""
        states = self._check_states(states)
        sizes = np.array([s.population.size for s in states])
        offsets = np.concatenate([[0], np.cumsum(sizes)])
        populations = [s.population for s in states]
        D = len(self.devices)
        shard = -(-int(offsets[-1]) // D)
        padding = D * shard - int(offsets[-1])
        if padding:  # copies of the first genome fill the last shard
            populations.append(populations[0].take(np.zeros(padding, np.int64)))
        combined = concatenate(populations)
        # Each shard a view of its rows: no copy of the combined population.
        parts = [Population(**{name: rows[d * shard:(d + 1) * shard] for name, rows in combined.arrays().items()})
                 for d in self.local_shards]
        compile_part = lambda part, sizes=None: compile_networks(
            part, activations=self.activations, depth_capacity=self.depth_capacity, min_sizes=sizes)
        compiled = [compile_part(part) for part in parts]
        local = np.array([n.sizes.values() for n in compiled], np.int32).max(axis=0)
        if self.multiprocess:
            local = np.asarray(multihost_utils.process_allgather(local)).max(axis=0)
        largest = ListSizes(*(int(size) for size in local))
        compiled = [nets if nets.sizes == largest else compile_part(part, largest)
                    for part, nets in zip(parts, compiled)]
        return BatchNetworks(self._assemble(compiled), offsets)

    def networks_grown(self, nets: BatchNetworks) -> bool:
        """Whether a shard outgrew the list sizes reserved for its size and capacities (a new compile)."""
        shard = nets.nets.size // len(self.devices)
        N, C = nets.nets.node_bias.shape[1], nets.nets.conn_weight.shape[1]
        n_fixed = nets.nets.num_fixed_inputs + nets.nets.num_outputs
        depth = self.depth_capacity or default_depth_capacity(N, nets.nets.num_fixed_inputs)
        return nets.nets.sizes != list_capacities(shard, N, C, n_fixed, nets.nets.num_outputs, depth)

    def _assemble(self, shards: list[Networks]) -> Networks:
        """One ``Networks`` of D shards, shard d on device d (the genome axis sharded over the mesh), from
        the shards of this process's devices."""
        devices = [self.devices[d] for d in self.local_shards]

        def leaf(*arrays):
            shape = (len(self.devices) * arrays[0].shape[0],) + arrays[0].shape[1:]
            local = [jax.device_put(a, device) for a, device in zip(arrays, devices)]
            return jax.make_array_from_single_device_arrays(shape, self.sharding, local)

        return jax.tree.map(leaf, *shards)

    def evaluator(self, device_fn: Callable) -> Callable:
        """The jitted, sharded call ``nets -> device_fn(nets)`` over all shards (cached per function: pass
        the same function object every generation)."""
        if device_fn not in self._evaluators:
            def checked(nets):
                out = device_fn(nets)
                for leaf in jax.tree.leaves(out):
                    if jnp.ndim(leaf) == 0 or jnp.shape(leaf)[0] != nets.size:
                        raise ValueError(f"device_fn: every output must have the leading genome axis ({nets.size} "
                                         f"genomes per shard), got shape {jnp.shape(leaf)}")
                return out

            spec = PartitionSpec(AXIS)
            # check_vma off: device functions are written for one device (e.g. a scan whose carry starts
            # from a constant), and every output is per genome, concatenated over the shards.
            mapped = jax.shard_map(checked, mesh=self.mesh, in_specs=(spec,), out_specs=spec, check_vma=False)
            self._evaluators[device_fn] = jax.jit(mapped)
        return self._evaluators[device_fn]

    def evaluate(self, device_fn: Callable, nets: BatchNetworks) -> list:
        """Every run's slice of one call of ``device_fn`` (host NumPy arrays, leading axis P_r).

        ``device_fn(nets)`` maps one shard's ``Networks`` (P genomes) to an array (or pytree of arrays) with
        the leading genome axis P, e.g. ``forward_population(nets, x)`` or a fitness (P,); it must be
        traceable (JAX operations only): it runs inside ``jax.shard_map``, once per device.
        """
        out = self.gather(self.evaluator(device_fn)(nets.nets))
        return self.slices(out, nets)

    def gather(self, out):
        """The device outputs as host NumPy arrays of every genome, on every process (across processes an
        all-gather: each process evaluated only its own shards)."""
        if self.multiprocess:
            return multihost_utils.process_allgather(out, tiled=True)
        return jax.device_get(out)

    @staticmethod
    def slices(out, nets: BatchNetworks) -> list:
        """Every run's slice of gathered outputs (leading axis P_r)."""
        return [jax.tree.map(lambda leaf: leaf[a:b], out) for a, b in zip(nets.offsets[:-1], nets.offsets[1:])]

    def tell(self, states: Sequence[NEATState], fitness: Sequence, eval_seconds: float | None = None,
             networks_grown: bool | None = None):
        """Every run's ``tell`` on its own fitness; ``eval_seconds`` (of the shared evaluation) is split among
        the runs in proportion to their genomes; ``networks_grown`` (``networks_grown(nets)``) goes to every
        run's ``info``. Returns (states, infos)."""
        states = self._check_states(states)
        if len(fitness) != self.size:
            raise ValueError(f"fitness: expected {self.size} arrays (one per run), got {len(fitness)}")
        total = sum(s.population.size for s in states)
        out = [neat.tell(state, f, None if eval_seconds is None else eval_seconds * state.population.size / total,
                         networks_grown=networks_grown)
               for neat, state, f in zip(self.neats, states, fitness)]
        return tuple(s for s, _ in out), [info for _, info in out]

    def step(self, states: Sequence[NEATState], device_fn: Callable, score_fn: Callable | None = None):
        """One generation of every run: compile, evaluate in one call, tell each run.

        The fitness of run r is ``score_fn(outputs_r)`` (host, NumPy) of its slice of ``device_fn``'s
        outputs, or that slice itself without ``score_fn``. Finishing the fitness on the host keeps it exact
        whatever genomes a run is batched with: XLA may reduce a fused loss in a different order for another
        population size, while every genome's network outputs are the same. Across processes the next
        states are checked to be the same on every process (``jaxneat.distributed.check_agreement``; a
        ``DivergenceError`` otherwise). Returns (states, infos, nets, timing), timing = {"compile_s",
        "eval_s", "gather_s", "reproduction_s", "agree_s"}: host compile, device evaluation with the
        scoring, the outputs' transfer to the host (an all-gather across processes), all runs' ``tell``, and
        the agreement check (0 in one process)."""
        start = time.perf_counter()
        nets = self.networks(states)
        compiled = time.perf_counter()
        out = jax.block_until_ready(self.evaluator(device_fn)(nets.nets))
        device_done = time.perf_counter()
        outputs = self.slices(self.gather(out), nets)
        gathered = time.perf_counter()
        fitness = outputs if score_fn is None else [score_fn(o) for o in outputs]
        evaluated = time.perf_counter()
        generation = states[0].generation
        states, infos = self.tell(states, fitness, eval_seconds=evaluated - start,
                                  networks_grown=self.networks_grown(nets))
        told = time.perf_counter()
        if self.multiprocess:
            check_agreement(generation, host_digest(states, fitness))
        timing = {"compile_s": compiled - start, "eval_s": (device_done - compiled) + (evaluated - gathered),
                  "gather_s": gathered - device_done, "reproduction_s": told - evaluated,
                  "agree_s": time.perf_counter() - told}
        return states, infos, nets, timing

    def run(self, device_fn: Callable, generations: int, seeds: Sequence[int] | None = None,
            states: Sequence[NEATState] | None = None, score_fn: Callable | None = None,
            on_generation: Callable | None = None):
        """Evolve every run for ``generations`` generations from ``init(seeds)`` (or from ``states``);
        ``on_generation(states, infos, timing)`` is called after each. Returns the final states."""
        if (seeds is None) == (states is None):
            raise ValueError("run: pass exactly one of seeds and states")
        states = self.init(seeds) if states is None else self._check_states(states)
        for _ in range(generations):
            states, infos, _, timing = self.step(states, device_fn, score_fn)
            if on_generation is not None:
                on_generation(states, infos, timing)
        return states

    def _check_states(self, states) -> tuple[NEATState, ...]:
        states = tuple(states)
        if len(states) != self.size:
            raise ValueError(f"states: expected {self.size} states (one per run), got {len(states)}")
        return states

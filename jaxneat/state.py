"""The whole state of a NEAT run (``NEATState``: population, species, innovation record, random generator
state, history) and ``replace_parameters``, which writes new parameters into chosen genomes of a state (e.g.
refined by gradient descent, ``jaxneat.refine``). Apart from the loop (``jaxneat.neat``) so that the
checkpoint, the reporters and the refinement read and write states without importing the loop."""

from __future__ import annotations

import dataclasses

import numpy as np

from jaxneat.config import NEATConfig
from jaxneat.genome import Genome, Population
from jaxneat.innovation import InnovationRecord
from jaxneat.species import SpeciesSet


@dataclasses.dataclass(frozen=True)
class NEATState:
    """Everything a run needs to continue: population, species, innovation record, random state, history."""

    config: NEATConfig
    generation: int  # index of the generation ``population`` belongs to (0 for the initial one)
    population: Population
    member_species: np.ndarray  # (P,) species index (into ``species``) of every genome
    species: SpeciesSet
    innovation: InnovationRecord
    compatibility_threshold: float
    rng_state: dict  # numpy PCG64 bit_generator.state (JSON-serialisable)
    best_genome: Genome | None  # best genome of all evaluated generations, with its fitness
    history: tuple[dict, ...]  # one ``info`` dict per ``tell``


def replace_parameters(state: NEATState, genomes, conn_weight=None, node_bias=None,
                       node_response=None) -> NEATState:
    """A state whose genomes ``genomes`` (indices) carry new parameters, e.g. refined by gradient descent.

    Each given array has shape (len(genomes), C) or (len(genomes), N) in the population's slot order (as the
    network's parameter arrays are); values in empty slots are ignored. The topology is unchanged.
    """
    genomes = np.asarray(genomes)
    pop = state.population.copy()
    for name, value, valid in (("conn_weight", conn_weight, pop.conn_valid),
                               ("node_bias", node_bias, pop.node_valid),
                               ("node_response", node_response, pop.node_valid)):
        if value is None:
            continue
        value = np.asarray(value, np.float32)
        target = getattr(pop, name)
        if value.shape != (genomes.size, target.shape[1]):
            raise ValueError(f"{name}: expected shape ({genomes.size}, {target.shape[1]}), got {value.shape}")
        if not np.isfinite(value[valid[genomes]]).all():
            raise ValueError(f"{name}: non-finite values in valid slots")
        target[genomes] = np.where(valid[genomes], value, 0.0)
    return dataclasses.replace(state, population=pop)

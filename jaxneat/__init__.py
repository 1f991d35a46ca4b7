"""jaxneat: NEAT (Stanley & Miikkulainen 2002) with padded genome arrays and whole-population JAX evaluation.

    neat = NEAT(NEATConfig.preset("paper", num_inputs=2, num_outputs=1))
    state = neat.init(seed=0)
    nets = neat.networks(state)               # device arrays of every genome
    state, info = neat.tell(state, fitness)   # fitness: (P,) array, maximised
    y = evaluate_genome(neat.best(state), x)  # one genome: x (batch, I) -> (batch, O)

Drawing a genome needs matplotlib, which ``import jaxneat`` does not load (about a second):
``from jaxneat.draw import draw``.
"""

from jaxneat.activations import ACTIVATION_NAMES, activation_index
from jaxneat.batch import BatchNetworks, NEATBatch
from jaxneat.checkpoint import load_checkpoint, save_checkpoint
from jaxneat.config import PRESETS, ConfigError, NEATConfig
from jaxneat.envs import episode_returns, evaluate_episodes, scaled_action
from jaxneat.evaluate import evaluate_genome, genome_network
from jaxneat.genome import (
    NODE_BIAS, NODE_HIDDEN, NODE_INPUT, NODE_OUTPUT, Genome, Population, concatenate, validate,
)
from jaxneat.genome_io import genome_from_dict, genome_to_dict, load_genome, save_genome
from jaxneat.innovation import InnovationRecord
from jaxneat.neat import NEAT, CompleteExtinctionError, RunResult
from jaxneat.state import NEATState, replace_parameters
from jaxneat.network import (
    Networks, compile_networks, forward, forward_population, population_evaluator, population_loss, with_parameters,
)
from jaxneat.recurrent import (
    RecurrentNetworks, compile_recurrent, recurrent_state, recurrent_step, recurrent_step_one,
)
from jaxneat.report import Checkpointer, Reporter, StdOutReporter, format_info
from jaxneat.species import SpeciesSet, compatibility

__all__ = [
    "ACTIVATION_NAMES", "activation_index",
    "BatchNetworks", "NEATBatch",
    "load_checkpoint", "save_checkpoint",
    "PRESETS", "ConfigError", "NEATConfig",
    "episode_returns", "evaluate_episodes", "scaled_action",
    "evaluate_genome", "genome_network",
    "NODE_BIAS", "NODE_HIDDEN", "NODE_INPUT", "NODE_OUTPUT", "Genome", "Population", "concatenate", "validate",
    "genome_from_dict", "genome_to_dict", "load_genome", "save_genome",
    "InnovationRecord",
    "NEAT", "CompleteExtinctionError", "NEATState", "RunResult", "replace_parameters",
    "Networks", "compile_networks", "forward", "forward_population", "population_evaluator", "population_loss",
    "with_parameters",
    "RecurrentNetworks", "compile_recurrent", "recurrent_state", "recurrent_step", "recurrent_step_one",
    "Checkpointer", "Reporter", "StdOutReporter", "format_info",
    "SpeciesSet", "compatibility",
]

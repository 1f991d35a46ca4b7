"""Evaluate one genome (a run's champion, a genome loaded from JSON) without building a population by hand.

    net = genome_network(genome)        # compiled once: a Networks without the genome axis
    y = forward(net, x)                 # x (I,) -> (O,), x (batch, I) -> (batch, O); jitted, reusable
    y = evaluate_genome(genome, x)      # the same in one call (compiles the genome every call)

Both go through the population path (``Population.from_genomes`` and ``compile_networks``), so a genome gives
exactly the network it is inside a run.
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import numpy as np

from jaxneat.genome import NODE_HIDDEN, NODE_OUTPUT, Genome, Population, capacity_for
from jaxneat.network import Networks, compile_networks, forward
from jaxneat.recurrent import RecurrentNetworks, compile_recurrent

__all__ = ["evaluate_genome", "genome_network"]


def genome_network(genome: Genome, activations: Sequence[int | str] | None = None, recurrent: bool = False,
                   node_capacity: int | None = None, conn_capacity: int | None = None) -> Networks | RecurrentNetworks:
    """The compiled network of one genome: a ``Networks`` without the leading genome axis, for ``forward``
    (``recurrent``: a ``RecurrentNetworks`` without it, for ``recurrent_step_one``).

    ``activations``: the activation functions (indices or names) the compiled code handles. The default, the
    functions the genome's hidden and output nodes use, is the cheapest correct set. ``node_capacity``,
    ``conn_capacity``: the slots of the compiled arrays (``capacity_for``: these when the genome fits, else the
    power of two that holds it; default the genome's own counts rounded up to powers of two). Pass a run's own
    set and capacities (``NEAT(config).activations``, ``config.node_capacity``, ``config.conn_capacity``) to
    give every genome of the run, and of every seed of its config, one shape: a jitted function of the
    networks then compiles once, where genomes of different sizes would each compile their own.
    """
    if not isinstance(genome, Genome):
        raise TypeError(f"genome: expected a jaxneat.Genome, got {type(genome).__name__} (compiled Networks "
                        "go to forward / forward_population directly)")
    if activations is None:
        computed = np.isin(genome.node_kind, (NODE_HIDDEN, NODE_OUTPUT))
        activations = np.unique(genome.node_activation[computed]).tolist()
    compile_population = compile_recurrent if recurrent else compile_networks
    population = Population.from_genomes([genome], capacity_for(genome.num_nodes, node_capacity),
                                         capacity_for(genome.num_connections, conn_capacity))
    nets = compile_population(population, activations=activations)
    return jax.tree.map(lambda leaf: leaf[0], nets)


def evaluate_genome(genome: Genome, x, activations: Sequence[int | str] | None = None) -> jax.Array:
    """The outputs of one genome: x (I,) -> (O,), x (batch, I) -> (batch, O), float32.

    Compiles the genome on every call; to evaluate one genome many times, call ``genome_network`` once and
    then ``forward(net, x)``. ``activations`` as for ``genome_network``.
    """
    return forward(genome_network(genome, activations), x)

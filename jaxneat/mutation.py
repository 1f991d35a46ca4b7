"""NEAT mutations as masked array operations over a whole population (Stanley & Miikkulainen 2002, 3.1).

- Weights, biases, responses: per gene, perturbed (Gaussian or uniform step) or replaced by a fresh initial
  value (neat-python's semantics; the paper's "80 % of genomes" is ``weight_mutate_genome_prob``).
- Activation and enabled-flag mutation, per gene.
- Add node: an enabled connection a -> b (or any, ``node_add_split_disabled``) is split; it is disabled and
  a -> new (weight 1) and new -> b (the old weight) are added; ``new`` is the node of that split for the whole
  run (``jaxneat.innovation``), or a node of its own with ``node_add_new_ids`` (neat-python).
- Add connection: between two nodes not yet connected (by any gene, enabled or not), drawn uniformly among
  all such pairs; for a feed-forward config only where it closes no cycle among all of the genome's
  connections, for a recurrent one (``feed_forward = false``) also backward connections and self-loops. With
  ``conn_add_pair = "random"`` (neat-python) one pair is drawn instead, the source among the inputs, bias
  node and hidden nodes, and nothing is added when it is not admissible (``counts["conn_add_rejected"]``), so
  fuller genomes grow more slowly.
- Delete node, delete connection (neat-python's; off by default): ``jaxneat.deletion``. They follow the
  additions; ``mutation_order = "neat-python"`` has neat-python's order instead (add node, delete node, add
  connection, delete connection, then the attribute mutations, of the new genes too).

Every function modifies the population it is given in place (the caller owns it) and returns the population,
which is a new, larger one when the capacities had to grow.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from jaxneat.arrays import EMPTY_KEY, lookup, unique, used_width
from jaxneat.activations import activation_index
from jaxneat.config import NEATConfig
from jaxneat.deletion import delete_connections, delete_nodes
from jaxneat.genome import CONN_FIELDS, NODE_FIELDS, NODE_HIDDEN, NODE_OUTPUT, Population, next_pow2
from jaxneat.graph import adjacency, node_slots, reachability
from jaxneat.innovation import InnovationRecord


def sample_initial(config: NEATConfig, gene: str, rng: np.random.Generator, size) -> np.ndarray:
    """Initial values of ``gene`` ("weight", "bias" or "response") as float32, per the config."""
    mean, stdev = getattr(config, f"{gene}_init_mean"), getattr(config, f"{gene}_init_stdev")
    lo, hi = getattr(config, f"{gene}_min_value"), getattr(config, f"{gene}_max_value")
    if getattr(config, f"{gene}_init_type") == "gaussian":
        values = rng.normal(mean, stdev, size) if stdev > 0 else np.full(size, mean)
    else:
        values = rng.uniform(max(lo, mean - 2 * stdev), min(hi, mean + 2 * stdev), size)
    return np.clip(values, lo, hi).astype(np.float32)


def mutate_values(values: np.ndarray, mask: np.ndarray, config: NEATConfig, gene: str,
                  rng: np.random.Generator) -> None:
    """Perturb or replace the masked entries of ``values`` in place (per-gene rates of ``gene``)."""
    rate, replace = getattr(config, f"{gene}_mutate_rate"), getattr(config, f"{gene}_replace_rate")
    if rate == 0.0 and replace == 0.0:
        return
    flat = values.reshape(-1)
    index = np.flatnonzero(mask)
    u = rng.random(index.size)
    perturbed = index[u < rate]
    replaced = index[(u >= rate) & (u < rate + replace)]
    power = getattr(config, f"{gene}_mutate_power")
    lo, hi = getattr(config, f"{gene}_min_value"), getattr(config, f"{gene}_max_value")
    if getattr(config, f"{gene}_mutate_type") == "gaussian":
        step = power * rng.standard_normal(perturbed.size)
    else:
        step = rng.uniform(-power, power, perturbed.size)
    flat[perturbed] = np.clip(flat[perturbed] + step, lo, hi)
    flat[replaced] = sample_initial(config, gene, rng, replaced.size)


class StructuralChoices(NamedTuple):
    """Which of ``size`` offspring get each structural mutation (boolean masks)."""

    add_node: np.ndarray
    add_conn: np.ndarray
    delete_node: np.ndarray
    delete_conn: np.ndarray


def structural_choices(config: NEATConfig, rng: np.random.Generator, size: int) -> StructuralChoices:
    """The structural mutations of ``size`` offspring.

    Independent draws, or with ``single_structural_mutation`` one draw that picks at most one of them, in
    neat-python's order add node, delete node, add connection, delete connection (the probabilities scaled down
    by their sum when it exceeds 1). The deletions are drawn only when their probabilities are not 0, so a
    config without them draws the same random numbers as before they existed.
    """
    p_add_node, p_add_conn = config.node_add_prob, config.conn_add_prob
    p_delete_node, p_delete_conn = config.node_delete_prob, config.conn_delete_prob
    if not config.single_structural_mutation:
        add_node, add_conn = rng.random(size) < p_add_node, rng.random(size) < p_add_conn
        drawn = lambda p: rng.random(size) < p if p > 0 else np.zeros(size, bool)  # noqa: E731
        return StructuralChoices(add_node, add_conn, drawn(p_delete_node), drawn(p_delete_conn))
    scale = max(1.0, p_add_node + p_delete_node + p_add_conn + p_delete_conn)
    u = rng.random(size) * scale
    bounds = np.cumsum([p_add_node, p_delete_node, p_add_conn, p_delete_conn])
    below = [u < bound for bound in bounds]
    return StructuralChoices(add_node=below[0], delete_node=below[1] & ~below[0], add_conn=below[2] & ~below[1],
                             delete_conn=below[3] & ~below[2])


def uniform_choice(mask: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """(R,) a column drawn uniformly among the True entries of each row of ``mask`` (R, M) (0 for an empty
    row): one random number per row."""
    pick = (rng.random(mask.shape[0]) * mask.sum(axis=1)).astype(np.int64)
    return np.argmax(np.cumsum(mask, axis=1) > pick[:, None], axis=1)


def mutate(pop: Population, rows: np.ndarray, config: NEATConfig, rng: np.random.Generator,
           record: InnovationRecord, counts: dict) -> tuple[Population, InnovationRecord]:
    """Apply every mutation to the genomes ``rows`` (boolean (P,) mask); structural counts go to ``counts``.

    The structural mutations are drawn first, so that with ``mutate_attributes_with_structure = false`` the
    structurally mutated offspring keep their parents' weights (and other attributes) unchanged.
    """
    if config.innovation_scope == "generation":  # these mutations are one generation's
        record = record.new_generation()
    chosen = StructuralChoices(*(rows & mask for mask in structural_choices(config, rng, pop.size)))
    structural = chosen.add_node | chosen.add_conn | chosen.delete_node | chosen.delete_conn
    attribute_rows = rows if config.mutate_attributes_with_structure else rows & ~structural
    if config.mutation_order == "neat-python":
        pop, record = add_nodes(pop, chosen.add_node, config, rng, record, counts)
        pop = delete_nodes(pop, chosen.delete_node, config, rng, counts)
        pop, record = add_connections(pop, chosen.add_conn, config, rng, record, counts)
        pop = delete_connections(pop, chosen.delete_conn, rng, counts)
        mutate_attributes(pop, attribute_rows, config, rng)
        return pop, record
    mutate_attributes(pop, attribute_rows, config, rng)
    pop, record = add_nodes(pop, chosen.add_node, config, rng, record, counts)
    pop, record = add_connections(pop, chosen.add_conn, config, rng, record, counts)
    pop = delete_nodes(pop, chosen.delete_node, config, rng, counts)
    pop = delete_connections(pop, chosen.delete_conn, rng, counts)
    return pop, record


def mutate_attributes(pop: Population, rows: np.ndarray, config: NEATConfig, rng: np.random.Generator) -> None:
    weight_rows = rows & (rng.random(pop.size) < config.weight_mutate_genome_prob)
    mutate_values(pop.conn_weight, weight_rows[:, None] & pop.conn_valid, config, "weight", rng)
    kind = pop.node_kind
    computed = rows[:, None] & pop.computed_nodes()
    mutate_values(pop.node_bias, computed, config, "bias", rng)
    mutate_values(pop.node_response, computed, config, "response", rng)
    if config.activation_mutate_rate > 0:
        mutable = computed if config.output_activation is None else computed & (kind == NODE_HIDDEN)
        index = np.flatnonzero(mutable)
        chosen = index[rng.random(index.size) < config.activation_mutate_rate]
        options = np.array([activation_index(a) for a in config.activation_options], np.int8)
        pop.node_activation.reshape(-1)[chosen] = options[rng.integers(0, options.size, chosen.size)]
    if config.enabled_mutate_rate > 0:
        index = np.flatnonzero(rows[:, None] & pop.conn_valid)
        chosen = index[rng.random(index.size) < config.enabled_mutate_rate]
        pop.conn_enabled.reshape(-1)[chosen] = rng.random(chosen.size) < 0.5


def make_room(pop: Population, nodes_needed: np.ndarray, conns_needed: np.ndarray, config: NEATConfig,
              counts: dict) -> tuple[Population, np.ndarray]:
    """Grow the capacities to the next power-of-two bucket when a genome needs more slots than are left.

    Returns the (possibly new) population and a mask of the genomes whose needs fit; needs beyond the
    config's maximum capacities are refused and counted (``counts["refused"]``).
    """
    fits = np.ones(len(nodes_needed), bool)
    if config.max_node_capacity:
        fits &= nodes_needed <= config.max_node_capacity
    if config.max_conn_capacity:
        fits &= conns_needed <= config.max_conn_capacity
    counts["refused"] = counts.get("refused", 0) + int(np.sum(~fits))
    if not fits.any():
        return pop, fits
    node_capacity = _bucket(pop.node_capacity, int(nodes_needed[fits].max()), config.max_node_capacity,
                            "nodes", counts)
    conn_capacity = _bucket(pop.conn_capacity, int(conns_needed[fits].max()), config.max_conn_capacity,
                            "conns", counts)
    if (node_capacity, conn_capacity) != (pop.node_capacity, pop.conn_capacity):
        pop = pop.with_capacity(node_capacity, conn_capacity)
    return pop, fits


def _bucket(current: int, largest: int, maximum: int, kind: str, counts: dict) -> int:
    """The next power of two that holds ``largest`` slots (at most ``maximum`` when set)."""
    if largest <= current:
        return current
    counts[f"grown_{kind}"] = counts.get(f"grown_{kind}", 0) + 1
    return min(next_pow2(largest), maximum) if maximum else next_pow2(largest)


def sort_genes(pop: Population, genomes: np.ndarray) -> None:
    """Restore the slot order (nodes by id, connections by innovation) of ``genomes`` in place."""
    for fields, key_field, valid_field in ((NODE_FIELDS, "node_id", "node_valid"),
                                           (CONN_FIELDS, "conn_innovation", "conn_valid")):
        # Slots past the rows' last valid gene are empty everywhere and stay where they are.
        valid = getattr(pop, valid_field).take(genomes, axis=0)
        used = used_width(valid)
        keys = np.where(valid[:, :used], getattr(pop, key_field).take(genomes, axis=0)[:, :used], EMPTY_KEY)
        unsorted = np.any(keys[:, 1:] < keys[:, :-1], axis=1)
        if not unsorted.any():
            continue
        rows = genomes[unsorted]
        # One flat gather and one flat scatter per field: every field has the same (P, capacity) layout.
        row_start = (rows * valid.shape[1])[:, None]
        source = row_start + np.argsort(keys[unsorted], axis=1, kind="stable")
        target = row_start + np.arange(used)
        for name in fields:
            field = getattr(pop, name)
            np.put(field, target, np.take(field, source))


def add_nodes(pop: Population, selected: np.ndarray, config: NEATConfig, rng: np.random.Generator,
              record: InnovationRecord, counts: dict) -> tuple[Population, InnovationRecord]:
    """Split one random enabled connection (any connection with ``node_add_split_disabled``) in every selected
    genome that has one."""
    def splittable(genomes):
        valid = pop.conn_valid[genomes]
        return valid if config.node_add_split_disabled else valid & pop.conn_enabled[genomes]

    genomes = np.flatnonzero(selected)
    genomes = genomes[np.any(splittable(genomes), axis=1)]
    if genomes.size == 0:
        return pop, record
    n_nodes, n_conns = pop.node_valid[genomes].sum(axis=1), pop.conn_valid[genomes].sum(axis=1)
    pop, fits = make_room(pop, n_nodes + 1, n_conns + 2, config, counts)
    genomes, n_nodes, n_conns = genomes[fits], n_nodes[fits], n_conns[fits]
    if genomes.size == 0:
        return pop, record
    enabled = splittable(genomes)
    if not config.node_add_split_bias and config.bias_node:
        from_bias = pop.conn_in[genomes] == config.num_inputs
        others = enabled & ~from_bias
        enabled = np.where(others.any(axis=1, keepdims=True), others, enabled)
    slot = uniform_choice(enabled, rng)
    a, b = pop.conn_in[genomes, slot], pop.conn_out[genomes, slot]
    weight = pop.conn_weight[genomes, slot]
    split = pop.conn_innovation[genomes, slot]

    if config.node_add_new_ids:
        new_node, record = record.fresh_node_ids(genomes.size)
    else:
        new_node, record = record.split_node_ids(split)
        _, held = node_slots(pop.node_id[genomes], pop.node_valid[genomes], new_node[:, None])
        held = held[:, 0]
        if held.any():
            # Re-splitting a re-enabled connection: the genome already holds that split's node.
            again, inverse = unique(split[held])
            fresh, record = record.fresh_node_ids(again.size)
            new_node[held] = fresh[inverse]
    innovations, record = record.connections(np.stack([a, new_node], 1), np.stack([new_node, b], 1),
                                             config.innovation_scope == "generation")

    pop.conn_enabled[genomes, slot] = False
    n = n_nodes
    pop.node_id[genomes, n] = new_node
    pop.node_kind[genomes, n] = NODE_HIDDEN
    pop.node_activation[genomes, n] = activation_index(config.activation_default)
    pop.node_bias[genomes, n] = 0.0 if config.node_add_zero_bias else sample_initial(config, "bias", rng,
                                                                                     genomes.size)
    pop.node_response[genomes, n] = sample_initial(config, "response", rng, genomes.size)
    pop.node_valid[genomes, n] = True
    c = n_conns[:, None] + np.arange(2)
    rows = genomes[:, None]
    pop.conn_in[rows, c] = np.stack([a, new_node], 1)
    pop.conn_out[rows, c] = np.stack([new_node, b], 1)
    pop.conn_weight[rows, c] = np.stack([np.ones_like(weight), weight], 1)
    pop.conn_enabled[rows, c] = True
    pop.conn_innovation[rows, c] = innovations
    pop.conn_valid[rows, c] = True
    sort_genes(pop, genomes)
    counts["node_added"] = counts.get("node_added", 0) + int(genomes.size)
    return pop, record


def add_connections(pop: Population, selected: np.ndarray, config: NEATConfig, rng: np.random.Generator,
                    record: InnovationRecord, counts: dict) -> tuple[Population, InnovationRecord]:
    """Add one new connection, uniform among the admissible pairs, to every selected genome."""
    genomes = np.flatnonzero(selected)
    if genomes.size == 0:
        return pop, record
    # Valid slots are a prefix: the pairs (in row-major order) and their closure need only the used slots.
    n_slots, n_used_conns = used_width(pop.node_valid[genomes]), used_width(pop.conn_valid[genomes])
    node_id, node_valid = pop.node_id[genomes, :n_slots], pop.node_valid[genomes, :n_slots]
    conn_valid = pop.conn_valid[genomes, :n_used_conns]
    in_slot, _ = lookup(node_id, node_valid, pop.conn_in[genomes, :n_used_conns])
    out_slot, _ = lookup(node_id, node_valid, pop.conn_out[genomes, :n_used_conns])
    adj = adjacency(n_slots, in_slot, out_slot, conn_valid)
    kind = pop.node_kind[genomes, :n_slots]
    target = node_valid & ((kind == NODE_HIDDEN) | (kind == NODE_OUTPUT))
    # Pair (u, v) is admissible when u -> v is new and, feed-forward, v does not already reach u (no cycle).
    admissible = ~adj
    if config.feed_forward:
        admissible &= ~np.swapaxes(reachability(adj), 1, 2)
        diagonal = np.arange(n_slots)
        admissible[:, diagonal, diagonal] = False
    if config.conn_add_pair == "random":
        # neat-python: one drawn pair (a target, then a source among the non-output nodes), kept if admissible
        rows = np.arange(genomes.size)
        v = uniform_choice(target, rng)
        u = uniform_choice(node_valid & (kind != NODE_OUTPUT), rng)
        flat, has_pair = u * n_slots + v, admissible[rows, u, v]
        counts["conn_add_rejected"] = counts.get("conn_add_rejected", 0) + int(np.sum(~has_pair))
    else:
        admissible = (admissible & node_valid[:, :, None] & target[:, None, :]).reshape(genomes.size, -1)
        has_pair = admissible.any(axis=1)
        counts["conn_add_no_pair"] = counts.get("conn_add_no_pair", 0) + int(np.sum(~has_pair))
        flat = uniform_choice(admissible, rng)
    genomes, flat = genomes[has_pair], flat[has_pair]
    node_id = node_id[has_pair]
    if genomes.size == 0:
        return pop, record
    n_conns = pop.conn_valid[genomes].sum(axis=1)
    pop, fits = make_room(pop, node_valid[has_pair].sum(axis=1), n_conns + 1, config, counts)
    genomes, flat, node_id, n_conns = genomes[fits], flat[fits], node_id[fits], n_conns[fits]
    if genomes.size == 0:
        return pop, record
    rows = np.arange(genomes.size)
    u, v = node_id[rows, flat // n_slots], node_id[rows, flat % n_slots]
    innovations, record = record.connections(u, v, config.innovation_scope == "generation")
    c = n_conns
    pop.conn_in[genomes, c] = u
    pop.conn_out[genomes, c] = v
    pop.conn_weight[genomes, c] = sample_initial(config, "weight", rng, genomes.size)
    pop.conn_enabled[genomes, c] = True
    pop.conn_innovation[genomes, c] = innovations
    pop.conn_valid[genomes, c] = True
    sort_genes(pop, genomes)
    counts["conn_added"] = counts.get("conn_added", 0) + int(genomes.size)
    return pop, record

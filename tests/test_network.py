"""jaxneat.network against an independent plain-Python evaluator, finite differences and compile counts."""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxneat import network, network_build
from jaxneat.activations import ACTIVATION_NAMES
from jaxneat.genome import NODE_BIAS, NODE_HIDDEN, NODE_INPUT, NODE_OUTPUT, Population
from jaxneat.network import (
    compile_networks,
    node_depths,
    reserved_sizes,
    forward,
    forward_population,
    population_loss,
    with_parameters,
)


def _logistic(v):
    return 1.0 / (1.0 + math.exp(-v)) if v >= 0 else math.exp(v) / (1.0 + math.exp(v))


REFERENCE_ACTIVATIONS = {
    "steep_sigmoid": lambda v: _logistic(4.9 * v),
    "sigmoid": _logistic,
    "tanh": math.tanh,
    "relu": lambda v: max(v, 0.0),
    "identity": lambda v: v,
    "sin": math.sin,
    "gauss": lambda v: math.exp(-v * v),
    "clamped": lambda v: min(max(v, -1.0), 1.0),
    "abs": abs,
    "neat_python_sigmoid": lambda v: 1.0 / (1.0 + math.exp(-max(-60.0, min(60.0, 5.0 * v)))),  # neat-python's
}
SMOOTH = [ACTIVATION_NAMES.index(n) for n in ("steep_sigmoid", "sigmoid", "tanh", "identity", "sin", "gauss",
                                              "neat_python_sigmoid")]


def random_population(rng, size, n_in, n_out, bias, node_capacity, conn_capacity, max_hidden, activations=None,
                      density=0.35):
    """Random valid feed-forward genomes in the padded layout, with disabled and invalid junk slots.

    Hidden node ids are random and large, connections are placed in a random order of a random topological
    order of the non-input nodes (so outputs may feed hidden nodes), disabled connections may point backwards,
    and empty connection slots hold garbage that must be ignored.
    """
    activations = list(range(len(ACTIVATION_NAMES))) if activations is None else activations
    n_src = n_in + int(bias)
    n_fixed = n_src + n_out
    pop = Population.empty(size, node_capacity, conn_capacity)
    for p in range(size):
        n_hidden = int(rng.integers(0, max_hidden + 1))
        hidden_ids = n_fixed + rng.choice(10_000, n_hidden, replace=False)
        ids = np.r_[np.arange(n_fixed), hidden_ids]
        kinds = [NODE_INPUT] * n_in + [NODE_BIAS] * int(bias) + [NODE_OUTPUT] * n_out + [NODE_HIDDEN] * n_hidden
        n = len(ids)
        pop.node_id[p, :n] = ids
        pop.node_kind[p, :n] = kinds
        pop.node_valid[p, :n] = True
        pop.node_activation[p, :n] = rng.choice(activations, n)
        pop.node_bias[p, :n] = rng.normal(size=n)
        pop.node_response[p, :n] = rng.uniform(0.5, 1.5, size=n)
        pop.node_bias[p, n:] = rng.normal(size=node_capacity - n)  # junk in empty slots
        order = rng.permutation(ids[n_src:])  # topological order of the non-input nodes
        pairs = []
        for j, target in enumerate(order):
            for source in np.r_[ids[:n_src], order[:j]]:
                if rng.random() < density:
                    pairs.append((int(source), int(target), True))
        for source, target, _ in list(pairs):
            if source >= n_src and rng.random() < 0.3:  # a disabled backward connection
                pairs.append((target, source, False))
        rng.shuffle(pairs)
        pairs = pairs[:conn_capacity]
        for c, (source, target, enabled) in enumerate(pairs):
            pop.conn_in[p, c], pop.conn_out[p, c] = source, target
            pop.conn_enabled[p, c] = enabled and rng.random() > 0.15
            pop.conn_valid[p, c] = True
            pop.conn_innovation[p, c] = c
        pop.conn_weight[p] = rng.normal(size=conn_capacity)
        pop.conn_in[p, len(pairs):] = rng.integers(-5, 20_000, conn_capacity - len(pairs))
        pop.conn_out[p, len(pairs):] = rng.integers(-5, 20_000, conn_capacity - len(pairs))
        pop.conn_enabled[p, len(pairs):] = rng.random(conn_capacity - len(pairs)) < 0.5
    return pop


def reference_forward(pop, p, x):
    """Plain-Python evaluation of genome p on one sample x (dicts, recursion, math functions)."""
    nodes = {}
    for slot in range(pop.node_capacity):
        if pop.node_valid[p, slot]:
            nodes[int(pop.node_id[p, slot])] = slot
    incoming = {node: [] for node in nodes}
    for c in range(pop.conn_capacity):
        if pop.conn_valid[p, c] and pop.conn_enabled[p, c]:
            incoming[int(pop.conn_out[p, c])].append((int(pop.conn_in[p, c]), float(pop.conn_weight[p, c])))
    inputs = [i for i, s in nodes.items() if pop.node_kind[p, s] == NODE_INPUT]
    given = {i: float(x[k]) for k, i in enumerate(sorted(inputs))}
    given.update({i: 1.0 for i, s in nodes.items() if pop.node_kind[p, s] == NODE_BIAS})
    memo = {}

    def value(node):
        if node in given:
            return given[node]
        if node not in memo:
            slot = nodes[node]
            total = sum(w * value(source) for source, w in incoming[node])
            pre = float(pop.node_bias[p, slot]) + float(pop.node_response[p, slot]) * total
            memo[node] = REFERENCE_ACTIVATIONS[ACTIVATION_NAMES[pop.node_activation[p, slot]]](pre)
        return memo[node]

    outputs = sorted(i for i, s in nodes.items() if pop.node_kind[p, s] == NODE_OUTPUT)
    return np.array([value(o) for o in outputs])


def reference_population(pop, x):
    return np.array([[reference_forward(pop, p, sample) for sample in x] for p in range(pop.size)])


CASES = [  # (seed, inputs, outputs, bias, node capacity, conn capacity, max hidden)
    (0, 3, 2, True, 16, 64, 8),
    (1, 2, 1, False, 12, 48, 7),
    (2, 5, 3, True, 24, 160, 14),
    (3, 1, 4, False, 10, 40, 0),
]


@pytest.mark.parametrize("case", CASES)
def test_forward_matches_reference_evaluator(case):
    seed, n_in, n_out, bias, n_cap, c_cap, max_hidden = case
    rng = np.random.default_rng(seed)
    pop = random_population(rng, 10, n_in, n_out, bias, n_cap, c_cap, max_hidden)
    x = rng.normal(size=(7, n_in)).astype(np.float32)
    nets = compile_networks(pop)
    expected = reference_population(pop, x)
    np.testing.assert_allclose(jax.vmap(forward, in_axes=(0, None))(nets, x), expected, rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(forward_population(nets, x), expected, rtol=1e-4, atol=1e-4)
    one = jax.tree.map(lambda a: a[3], nets)
    np.testing.assert_allclose(forward(one, x[2]), reference_forward(pop, 3, x[2]), rtol=1e-4, atol=1e-4)


def minimal_population(rng, size, n_in, n_out):
    """Every input and the bias connected to every output, no hidden node (NEAT's starting genomes)."""
    pop = Population.empty(size, n_in + 1 + n_out + 3, (n_in + 1) * n_out)
    n_fixed = n_in + 1 + n_out
    pop.node_id[:, :n_fixed] = np.arange(n_fixed)
    pop.node_kind[:, :n_fixed] = [NODE_INPUT] * n_in + [NODE_BIAS] + [NODE_OUTPUT] * n_out
    pop.node_valid[:, :n_fixed] = True
    pop.node_activation[:, :n_fixed] = rng.integers(0, len(ACTIVATION_NAMES), (size, n_fixed))
    pop.node_bias[:, :n_fixed] = rng.normal(size=(size, n_fixed))
    pop.node_response[:, :n_fixed] = rng.uniform(0.5, 1.5, (size, n_fixed))
    pairs = [(i, n_in + 1 + o) for i in range(n_in + 1) for o in range(n_out)]
    pop.conn_in[:], pop.conn_out[:] = np.array(pairs).T[:, None, :]
    pop.conn_weight[:] = rng.normal(size=pop.conn_weight.shape)
    pop.conn_enabled[:] = pop.conn_valid[:] = True
    pop.conn_innovation[:] = np.arange(len(pairs))
    return pop


def test_minimal_genomes_have_only_padding_in_the_lists():
    rng = np.random.default_rng(4)
    pop = minimal_population(rng, 6, 4, 3)
    nets = compile_networks(pop)
    assert np.all(np.asarray(nets.conn_final_entry) == -1) and np.all(np.asarray(nets.conn_level_entry) == -1)
    assert np.all(np.asarray(nets.node_pool) == -1) and np.all(np.asarray(nets.levels) == 0)
    x = rng.normal(size=(5, 4)).astype(np.float32)
    expected = reference_population(pop, x)
    np.testing.assert_allclose(forward_population(nets, x), expected, rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(jax.vmap(forward, in_axes=(0, None))(nets, x), expected, rtol=1e-4, atol=1e-4)


def test_population_covers_the_hard_cases():
    """The random genomes of CASES really contain what the reference test is meant to exercise."""
    found = dict(hidden_without_input=False, output_without_input=False, output_feeds_hidden=False,
                 disabled=False, depth_above_3=False)
    for seed, n_in, n_out, bias, n_cap, c_cap, max_hidden in CASES:
        pop = random_population(np.random.default_rng(seed), 10, n_in, n_out, bias, n_cap, c_cap, max_hidden)
        active = pop.conn_valid & pop.conn_enabled
        found["disabled"] |= bool((pop.conn_valid & ~pop.conn_enabled).any())
        for p in range(pop.size):
            kind_of = {int(i): k for i, k, v in zip(pop.node_id[p], pop.node_kind[p], pop.node_valid[p]) if v}
            targets = set(pop.conn_out[p][active[p]].tolist())
            for node, kind in kind_of.items():
                found["hidden_without_input"] |= kind == NODE_HIDDEN and node not in targets
                found["output_without_input"] |= kind == NODE_OUTPUT and node not in targets
            found["output_feeds_hidden"] |= any(
                kind_of[a] == NODE_OUTPUT and kind_of[b] == NODE_HIDDEN
                for a, b in zip(pop.conn_in[p][active[p]], pop.conn_out[p][active[p]]))
        found["depth_above_3"] |= int(np.max(compile_networks(pop).levels)) >= 2
    assert all(found.values()), found


def test_forward_population_equals_vmapped_forward_and_chunks():
    rng = np.random.default_rng(5)
    pop = random_population(rng, 9, 4, 3, True, 20, 100, 10)
    nets = compile_networks(pop)
    x = rng.normal(size=(23, 4)).astype(np.float32)
    expected = jax.vmap(forward, in_axes=(0, None))(nets, x)
    np.testing.assert_allclose(forward_population(nets, x), expected, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(forward_population(nets, x, chunk_size=5), expected, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(forward_population(nets, x[4]), expected[:, 4], rtol=1e-6, atol=1e-6)


def test_per_genome_inputs():
    """x (P, S, I): every genome on its own samples, as a batch of simulated arms would need."""
    rng = np.random.default_rng(12)
    pop = random_population(rng, 7, 3, 2, True, 16, 64, 8)
    nets = compile_networks(pop)
    x = rng.normal(size=(7, 9, 3)).astype(np.float32)
    y = rng.normal(size=(7, 9, 2)).astype(np.float32)
    expected = jax.vmap(forward)(nets, x)
    np.testing.assert_allclose(forward_population(nets, x, chunk_size=4), expected, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(population_loss(nets, x, y, squared_error, chunk_size=4),
                               jnp.sum(jnp.square(expected - y), axis=(1, 2)), rtol=1e-5)


def squared_error(prediction, target):
    return jnp.sum(jnp.square(prediction - target))


@pytest.mark.parametrize("chunk_size", [1, 6, 25, 1024])
def test_population_loss_equals_unchunked_sum(chunk_size):
    rng = np.random.default_rng(6)
    pop = random_population(rng, 8, 3, 2, True, 16, 64, 8)
    nets = compile_networks(pop)
    x = rng.normal(size=(25, 3)).astype(np.float32)
    y = rng.normal(size=(25, 2)).astype(np.float32)
    expected = jnp.sum(jnp.square(forward_population(nets, x) - y), axis=(1, 2))
    got = population_loss(nets, x, y, squared_error, chunk_size=chunk_size)
    np.testing.assert_allclose(got, expected, rtol=1e-5)


def test_gradients_match_finite_differences_of_the_reference():
    rng = np.random.default_rng(7)
    pop = random_population(rng, 4, 3, 2, True, 14, 60, 6, activations=SMOOTH)
    nets = compile_networks(pop)
    x = rng.normal(size=(5, 3)).astype(np.float32)
    y = rng.normal(size=(5, 2)).astype(np.float32)

    def loss(conn_weight, node_bias):
        return jnp.sum(population_loss(with_parameters(nets, conn_weight, node_bias), x, y, squared_error, 2))

    grad_w, grad_b = jax.grad(loss, argnums=(0, 1))(nets.conn_weight, nets.node_bias)

    def loss_one_by_one(conn_weight, node_bias):  # the same loss through vmap(forward)
        outputs = jax.vmap(forward, in_axes=(0, None))(with_parameters(nets, conn_weight, node_bias), x)
        return jnp.sum(jnp.square(outputs - y))

    for got, expected in zip(jax.grad(loss_one_by_one, argnums=(0, 1))(nets.conn_weight, nets.node_bias),
                             (grad_w, grad_b)):
        np.testing.assert_allclose(got, expected, rtol=1e-4, atol=1e-6)

    def reference_loss(p, population):
        return sum(float(np.sum((reference_forward(population, p, s) - t) ** 2)) for s, t in zip(x, y))

    active = pop.conn_valid & pop.conn_enabled
    fed = pop.node_valid & np.isin(pop.node_kind, [NODE_HIDDEN, NODE_OUTPUT])
    eps = 1e-4
    for field, grad, relevant in (("conn_weight", grad_w, active), ("node_bias", grad_b, fed)):
        assert np.all(np.asarray(grad)[~relevant] == 0.0), f"{field}: gradient on slots with no effect"
        for p, slot in np.argwhere(relevant)[rng.permutation(int(relevant.sum()))[:12]]:
            shifted = []
            for sign in (1, -1):
                moved = dataclasses.replace(pop, **{field: getattr(pop, field).astype(np.float64)})
                getattr(moved, field)[p, slot] += sign * eps
                shifted.append(reference_loss(p, moved))
            numeric = (shifted[0] - shifted[1]) / (2 * eps)
            np.testing.assert_allclose(grad[p, slot], numeric, rtol=2e-3, atol=2e-4,
                                       err_msg=f"{field}[{p},{slot}]")


def test_parameters_map_one_to_one_onto_genome_slots():
    """Parameters swapped into compiled networks act exactly like the same arrays written into the genomes."""
    rng = np.random.default_rng(8)
    pop = random_population(rng, 5, 2, 2, True, 12, 40, 5)
    nets = compile_networks(pop)
    new = dict(conn_weight=rng.normal(size=pop.conn_weight.shape).astype(np.float32),
               node_bias=rng.normal(size=pop.node_bias.shape).astype(np.float32),
               node_response=rng.uniform(0.5, 2, size=pop.node_response.shape).astype(np.float32))
    written = dataclasses.replace(pop, **new)
    x = rng.normal(size=(6, 2)).astype(np.float32)
    np.testing.assert_allclose(forward_population(with_parameters(nets, **new), x),
                               reference_population(written, x), rtol=1e-4, atol=1e-4)
    with pytest.raises(ValueError, match="conn_weight"):
        with_parameters(nets, new["conn_weight"][:, :3])


def shape_signature(nets):
    """What the compiled code depends on: the tree structure (with its static fields) and leaf shapes."""
    return jax.tree.structure(nets), tuple(leaf.shape for leaf in jax.tree.leaves(nets))


def test_shapes_depend_only_on_size_capacities_and_activations():
    """Populations of different topologies and depths (one genome 1 deep, another 9) compile to the same
    shapes, so one compiled function serves them all; a population needing more than the reserved lists
    doubles them (logged), and the result stays exact."""
    population_loss._clear_cache()
    traces = []

    @jax.jit
    def traced_forward(nets, x):
        traces.append(1)
        return forward_population(nets, x), jax.vmap(forward, in_axes=(0, None))(nets, x)

    x = np.ones((4, 3), np.float32)
    signatures, depths, topologies = set(), set(), set()
    for seed in range(8):
        rng = np.random.default_rng(1000 + seed)
        pop = random_population(rng, 6, 3, 2, True, 16, 64, 1 + seed)
        nets = compile_networks(pop)
        signatures.add(shape_signature(nets))
        depths.add(int(np.max(nets.depth)))
        topologies.add((pop.conn_in.tobytes(), pop.conn_enabled.tobytes()))
        traced_forward(nets, x)
        population_loss(nets, x, np.zeros((4, 2), np.float32), squared_error, chunk_size=2)
    assert len(topologies) == 8 and len(depths) >= 4 and len(signatures) == 1
    assert len(traces) == 1 and population_loss._cache_size() == 1
    assert nets.sizes == reserved_sizes(pop)


def test_lists_double_when_a_population_needs_more_than_reserved(caplog):
    rng = np.random.default_rng(21)
    pop = random_population(rng, 6, 3, 2, True, 24, 160, 17, density=0.6)
    reserve = reserved_sizes(pop)
    tight = dataclasses.replace(reserve, level_nodes=1, level_conns=2, depth_capacity=3)
    doubled = tight.doubled_until(dataclasses.replace(reserve, level_nodes=5, level_conns=2,
                                                      depth_capacity=9))
    assert (doubled.level_nodes, doubled.level_conns, doubled.depth_capacity) == (8, 2, 12)
    with caplog.at_level("WARNING", logger="jaxneat"):
        nets = compile_networks(pop, depth_capacity=3)
    assert "lists grown" in caplog.text and nets.sizes.depth_capacity > 3
    assert nets.sizes.depth_capacity >= int(np.max(nets.depth))
    x = rng.normal(size=(5, 3)).astype(np.float32)
    expected = reference_population(pop, x)
    np.testing.assert_allclose(forward_population(nets, x), expected, rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(jax.vmap(forward, in_axes=(0, None))(nets, x), expected, rtol=1e-4, atol=1e-4)


def test_level_lists_double_when_the_population_needs_more():
    # 200 dense genomes: more level nodes and connections into them than reserved, several blocks of
    # sources, of nodes and connections on a level, and of connections into outputs.
    rng = np.random.default_rng(22)
    pop = random_population(rng, 200, 3, 2, True, 24, 160, 17, density=0.6)
    reserve, nets = reserved_sizes(pop), compile_networks(pop)
    assert nets.sizes.level_nodes > reserve.level_nodes and nets.sizes.level_conns > reserve.level_conns
    level = np.asarray(nets.node_level)
    assert np.bincount(level[level >= 0])[0] > network.CONN_BLOCK  # each fed by a non-input node
    assert np.sum(np.asarray(nets.conn_final_entry) >= 0) > 2 * network.CONN_BLOCK
    x = rng.normal(size=(5, 3)).astype(np.float32)
    np.testing.assert_allclose(forward_population(nets, x), reference_population(pop, x), rtol=1e-4, atol=1e-4)


def reference_depths(pop, p):
    """Depth of every node of genome p: longest path (in connections) from an input or the bias node."""
    incoming = {}
    for c in range(pop.conn_capacity):
        if pop.conn_valid[p, c] and pop.conn_enabled[p, c]:
            incoming.setdefault(int(pop.conn_out[p, c]), []).append(int(pop.conn_in[p, c]))
    sources = {int(i) for i, k, v in zip(pop.node_id[p], pop.node_kind[p], pop.node_valid[p])
               if v and k in (NODE_INPUT, NODE_BIAS)}

    def depth(node):
        if node in sources:
            return 0
        return 1 + max((depth(s) for s in incoming.get(node, [])), default=0)

    return {int(i): depth(int(i)) for i, v in zip(pop.node_id[p], pop.node_valid[p]) if v}, incoming


def test_device_steps_follow_the_deepest_network_not_the_capacity():
    """Level steps in use = depth levels of nodes that feed other nodes (the outputs take one final step)."""
    rng = np.random.default_rng(9)
    pop = random_population(rng, 6, 2, 1, True, 64, 256, 10)
    nets = compile_networks(pop)
    deepest, deepest_feeder = 0, 1
    host_depths = node_depths(pop)
    for p in range(pop.size):
        depths, incoming = reference_depths(pop, p)
        valid = np.flatnonzero(pop.node_valid[p])
        assert {int(pop.node_id[p, n]): int(host_depths[p, n]) for n in valid} == depths
        deepest = max(deepest, max(depths.values()))
        feeders = {s for sources in incoming.values() for s in sources if depths[s] > 0}
        deepest_feeder = max([deepest_feeder] + [depths[s] for s in feeders])
    assert deepest >= 6 and deepest_feeder >= 5
    assert int(np.max(nets.levels)) == deepest_feeder - 1  # level steps in use, traced
    assert np.array_equal(np.asarray(nets.depth), host_depths.max(axis=1))


def test_cycle_is_reported_with_the_genome_index():
    pop = random_population(np.random.default_rng(10), 5, 2, 1, True, 10, 30, 3)
    pop.node_valid[3, 4] = True
    pop.node_kind[3, 4] = NODE_HIDDEN
    pop.node_id[3, 4] = 777
    free = int(pop.conn_valid[3].sum())
    for c, (a, b) in enumerate([(777, 3), (3, 777), (0, 777)]):
        pop.conn_in[3, free + c], pop.conn_out[3, free + c] = a, b
        pop.conn_enabled[3, free + c] = pop.conn_valid[3, free + c] = True
    with pytest.raises(ValueError, match=r"genome 3: .*cycle"):
        compile_networks(pop)
    pop.conn_enabled[3, free + 1] = False  # the same edge disabled: a DAG again
    compile_networks(pop)
    pop.conn_in[3, free + 1] = pop.conn_out[3, free + 1] = 777
    pop.conn_enabled[3, free + 1] = True  # a self-loop
    with pytest.raises(ValueError, match=r"genome 3: .*cycle"):
        compile_networks(pop)


def test_bad_input_gets_a_clear_error():
    rng = np.random.default_rng(11)
    base = random_population(rng, 4, 2, 1, True, 10, 30, 3)
    nets = compile_networks(base)
    with pytest.raises(ValueError, match=r"x has shape \(5, 3\)"):
        forward_population(nets, np.zeros((5, 3), np.float32))

    pop = dataclasses.replace(base, conn_in=base.conn_in.copy())
    pop.conn_in[2, 0] = 9999
    with pytest.raises(ValueError, match="genome 2: connection slot 0 .* node id 9999"):
        compile_networks(pop)

    pop = dataclasses.replace(base, conn_out=base.conn_out.copy())
    pop.conn_out[1, 0] = 0
    with pytest.raises(ValueError, match="genome 1: enabled connection slot 0 ends in an input"):
        compile_networks(pop)

    pop = dataclasses.replace(base, node_activation=base.node_activation.copy())
    pop.node_activation[:] = ACTIVATION_NAMES.index("tanh")
    compile_networks(pop, activations=["tanh"])
    pop.node_activation[0, 3] = ACTIVATION_NAMES.index("sin")
    with pytest.raises(ValueError, match="genome 0: node slot 3 uses activation 'sin'"):
        compile_networks(pop, activations=["tanh"])

    pop = dataclasses.replace(base, node_kind=base.node_kind.copy())
    pop.node_kind[2, 3] = NODE_HIDDEN
    with pytest.raises(ValueError, match="genome 2: fixed node slots"):
        compile_networks(pop)


@pytest.mark.parametrize("case", CASES)
def test_node_lookup_by_table_and_by_sort_agree(case, monkeypatch):
    """Node ids are looked up in a dense (genome, id) table while the ids are small and by a sort otherwise:
    both give the same arrays, and the same errors."""
    seed, n_in, n_out, bias, n_cap, c_cap, max_hidden = case
    pop = random_population(np.random.default_rng(seed), 10, n_in, n_out, bias, n_cap, c_cap, max_hidden)
    compiled = {}
    for path, factor in (("table", 10**9), ("sort", 0)):
        monkeypatch.setattr(network_build, "_DENSE_LOOKUP_FACTOR", factor)
        compiled[path] = compile_networks(pop)
        bad = dataclasses.replace(pop, conn_in=pop.conn_in.copy())
        row, slot = np.argwhere(pop.conn_valid & pop.conn_enabled)[-1]
        bad.conn_in[row, slot] = int(pop.node_id.max()) + 1  # no node has it
        with pytest.raises(ValueError, match=f"genome {row}: connection slot {slot} .* node id"):
            compile_networks(bad)
        hidden = np.argwhere(pop.node_valid & (pop.node_kind == NODE_HIDDEN))
        if hidden.size:  # a hidden node given the id of input 0 (the fixed slots must agree across genomes)
            (genome, node), bad = hidden[0], dataclasses.replace(pop, node_id=pop.node_id.copy())
            bad.node_id[genome, node] = bad.node_id[genome, 0]
            with pytest.raises(ValueError, match=f"genome {genome}: node id {bad.node_id[genome, 0]} appears in two"):
                compile_networks(bad)
    for name, table in vars(compiled["table"]).items():
        if isinstance(table, np.ndarray):
            np.testing.assert_array_equal(table, getattr(compiled["sort"], name), err_msg=name)

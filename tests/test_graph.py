"""jaxneat.graph against plain-Python graph searches on random small graphs: cycles, reachability, longest
and shortest paths."""

import numpy as np
import pytest

from jaxneat.graph import adjacency, has_cycle, longest_paths, reachability, shortest_paths


def random_graphs(seed, genomes=6, nodes=6, edges=8, acyclic=False):
    """(in_slot, out_slot, mask) of `genomes` random graphs, and their edge lists."""
    rng = np.random.default_rng(seed)
    src = rng.integers(0, nodes, (genomes, edges))
    dst = rng.integers(0, nodes, (genomes, edges))
    if acyclic:  # edges only from lower to higher slots
        src, dst = np.minimum(src, dst), np.maximum(src, dst)
        keep = src != dst
    else:
        keep = np.ones_like(src, bool)
    mask = keep & (rng.random((genomes, edges)) < 0.8)
    lists = [[(int(a), int(b)) for a, b, m in zip(src[g], dst[g], mask[g]) if m] for g in range(genomes)]
    return src, dst, mask, lists


def reach_of(edges, nodes):
    """reach[i][j]: a path of one or more edges from i to j (depth-first search)."""
    out = {i: [b for a, b in edges if a == i] for i in range(nodes)}
    reach = np.zeros((nodes, nodes), bool)
    for start in range(nodes):
        stack = list(out[start])
        while stack:
            j = stack.pop()
            if not reach[start, j]:
                reach[start, j] = True
                stack += out[j]
    return reach


@pytest.mark.parametrize("seed", range(4))
def test_reachability_and_cycles_match_a_depth_first_search(seed):
    nodes = 6
    src, dst, mask, lists = random_graphs(seed, nodes=nodes)
    reach = reachability(adjacency(nodes, src, dst, mask))
    cycles = has_cycle(nodes, src, dst, mask)
    for g, edges in enumerate(lists):
        expected = reach_of(edges, nodes)
        assert (reach[g] == expected).all()
        assert cycles[g] == expected.diagonal().any()


@pytest.mark.parametrize("seed", range(4))
def test_longest_and_shortest_paths_match_plain_python(seed):
    genomes, nodes = 5, 7
    src, dst, mask, lists = random_graphs(seed, genomes, nodes, edges=10, acyclic=True)
    g_of_edge, e = np.nonzero(mask)
    flat_src, flat_dst = g_of_edge * nodes + src[g_of_edge, e], g_of_edge * nodes + dst[g_of_edge, e]
    sources = np.zeros((genomes, nodes), bool)
    sources[:, 0] = True
    depth = longest_paths(np.zeros((genomes, nodes), np.int64), flat_src, flat_dst, g_of_edge)
    hops = shortest_paths(sources, flat_src, flat_dst)
    for g, edges in enumerate(lists):
        longest = [0] * nodes
        for j in range(nodes):  # slots are in topological order (edges go up)
            longest[j] = max([longest[a] + 1 for a, b in edges if b == j], default=0)
        assert depth[g].tolist() == longest
        shortest = {0: 0}
        frontier = [0]
        while frontier:
            frontier = [b for a, b in edges if a in frontier and b not in shortest]
            for b in frontier:
                shortest.setdefault(b, 1 + min(shortest[a] for a, c in edges if c == b and a in shortest))
        assert hops[g].tolist() == [shortest.get(j, 1) for j in range(nodes)]  # 1 for the unreached


@pytest.mark.parametrize("seed", range(3))
def test_longest_paths_with_a_base_and_any_slot_order_match_plain_python(seed):
    """Nodes in random slot order (not topological), a base depth per node, several edges into one node,
    duplicate edges: the depth is max(base, 1 + deepest predecessor), as a recursive search gives."""
    rng = np.random.default_rng(100 + seed)
    genomes, nodes = 40, 12
    src, dst, mask, lists = random_graphs(seed + 10, genomes, nodes, edges=30, acyclic=True)
    relabel = np.array([rng.permutation(nodes) for _ in range(genomes)])  # slot of node i in genome g
    base = rng.integers(0, 3, (genomes, nodes))
    g_of_edge, e = np.nonzero(mask)
    flat_src = g_of_edge * nodes + relabel[g_of_edge, src[g_of_edge, e]]
    flat_dst = g_of_edge * nodes + relabel[g_of_edge, dst[g_of_edge, e]]
    depth = longest_paths(base, flat_src, flat_dst, g_of_edge)
    for g, edges in enumerate(lists):
        memo = {}

        def longest(j):
            if j not in memo:
                memo[j] = max([base[g, relabel[g, j]]] + [longest(a) + 1 for a, b in edges if b == j])
            return memo[j]

        assert [depth[g, relabel[g, j]] for j in range(nodes)] == [longest(j) for j in range(nodes)]


def test_longest_paths_names_a_cyclic_genome():
    # two genomes of 2 nodes (flat index p * 2 + slot): genome 0 is 0 -> 1, genome 1 also has 1 -> 0
    src, dst = np.array([0, 2, 3]), np.array([1, 3, 2])
    with pytest.raises(ValueError, match=r"genome 1: .*cyclic genomes: \[1\]"):
        longest_paths(np.zeros((2, 2), np.int64), src, dst, np.array([0, 1, 1]))


def test_has_cycle_agrees_with_a_depth_first_search_on_thousands_of_random_graphs():
    """The edge-list peeling against search, on 4,000 graphs of 2 to 40 nodes, with and without cycles."""
    for seed, (nodes, edges) in enumerate(((2, 3), (5, 8), (12, 30), (40, 60))):
        for acyclic in (False, True):
            src, dst, mask, lists = random_graphs(seed, genomes=500, nodes=nodes, edges=edges, acyclic=acyclic)
            expected = [reach_of(edge_list, nodes).diagonal().any() for edge_list in lists]
            np.testing.assert_array_equal(has_cycle(nodes, src, dst, mask), expected)
            assert any(expected) != acyclic  # the random graphs do hold cycles, the acyclic ones none

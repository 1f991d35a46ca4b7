"""jaxneat.graph: the vectorised cycle check and depths against plain-Python graph searches on random graphs."""

import numpy as np

from jaxneat.graph import has_cycle, longest_paths


def python_has_cycle(num_nodes, edges):
    """Depth-first search with three colours: an edge into a node on the current path closes a cycle."""
    successors = {n: [] for n in range(num_nodes)}
    for u, v in edges:
        successors[u].append(v)
    colour = [0] * num_nodes  # 0 unseen, 1 on the path, 2 done

    def visit(n):
        colour[n] = 1
        for m in successors[n]:
            if colour[m] == 1 or (colour[m] == 0 and visit(m)):
                return True
        colour[n] = 2
        return False

    return any(colour[n] == 0 and visit(n) for n in range(num_nodes))


def random_graphs(rng, count, num_nodes, max_edges, acyclic):
    """(in_slot, out_slot, mask) of ``count`` random graphs; acyclic ones only have edges i -> j with i < j
    under a random node order."""
    in_slot = rng.integers(0, num_nodes, (count, max_edges))
    out_slot = rng.integers(0, num_nodes, (count, max_edges))
    if acyclic:
        for r in range(count):
            order = rng.permutation(num_nodes)
            low, high = np.minimum(in_slot[r], out_slot[r]), np.maximum(in_slot[r], out_slot[r])
            in_slot[r], out_slot[r] = order[low], order[high]
    mask = rng.random((count, max_edges)) < rng.random((count, 1))
    return in_slot, out_slot, mask & ~(acyclic & (in_slot == out_slot))  # acyclic: no self-loops


def test_has_cycle_agrees_with_a_depth_first_search_on_thousands_of_random_graphs():
    rng = np.random.default_rng(0)
    for acyclic in (False, True):
        for num_nodes, max_edges in ((2, 3), (5, 8), (12, 30), (40, 60)):
            in_slot, out_slot, mask = random_graphs(rng, 500, num_nodes, max_edges, acyclic)
            expected = [python_has_cycle(num_nodes, [(in_slot[r, c], out_slot[r, c]) for c in np.flatnonzero(mask[r])])
                        for r in range(len(mask))]
            got = has_cycle(num_nodes, in_slot, out_slot, mask)
            np.testing.assert_array_equal(got, expected)
            assert acyclic != any(expected)  # random graphs do have cycles; the acyclic ones none


def test_longest_paths_agree_with_a_plain_python_relaxation():
    rng = np.random.default_rng(1)
    count, num_nodes = 200, 10
    in_slot, out_slot, mask = random_graphs(rng, count, num_nodes, 20, acyclic=True)
    rows, cols = np.nonzero(mask)
    src, dst = rows * num_nodes + in_slot[rows, cols], rows * num_nodes + out_slot[rows, cols]
    depth = longest_paths(np.zeros((count, num_nodes), np.int64), src, dst, rows)
    for r in range(count):
        expected = [0] * num_nodes
        edges = [(in_slot[r, c], out_slot[r, c]) for c in np.flatnonzero(mask[r])]
        for _ in range(num_nodes):
            for u, v in edges:
                expected[v] = max(expected[v], expected[u] + 1)
        np.testing.assert_array_equal(depth[r], expected)

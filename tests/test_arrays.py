"""jaxneat.arrays against plain-Python references on random inputs: ranks within groups, unique, sorted row
lookups, the used width of a padded array."""

import numpy as np
import pytest

from jaxneat.arrays import group_ranks, lookup, rank_in_groups, run_starts, unique, used_width


def test_group_ranks_count_up_within_each_group():
    counts = np.array([3, 0, 1, 4])
    assert group_ranks(counts).tolist() == [0, 1, 2, 0, 0, 1, 2, 3]
    assert group_ranks(np.zeros(2, np.int64)).tolist() == []


@pytest.mark.parametrize("seed", range(5))
def test_rank_in_groups_is_the_position_in_the_sorted_group(seed):
    rng = np.random.default_rng(seed)
    group = rng.integers(0, 4, 30)
    key = rng.integers(0, 5, 30)  # ties: equal keys rank by position
    expected = np.empty(30, np.int64)
    for g in set(group.tolist()):
        members = sorted(np.flatnonzero(group == g), key=lambda i: (key[i], i))
        for rank, i in enumerate(members):
            expected[i] = rank
    assert rank_in_groups(group, key).tolist() == expected.tolist()
    by_position = rank_in_groups(group)
    assert all(by_position[i] == np.sum(group[:i] == group[i]) for i in range(30))



def test_run_starts_mark_the_first_element_of_each_run():
    rng = np.random.default_rng(4)
    for size in (0, 1, 2, 50):
        values = np.sort(rng.integers(0, 6, size))
        expected = [i == 0 or values[i] != values[i - 1] for i in range(size)]
        assert run_starts(values).tolist() == expected


def test_unique_matches_numpy():
    values = np.random.default_rng(0).integers(-5, 5, (4, 6))
    distinct, index = unique(values)
    expected, inverse = np.unique(values, return_inverse=True)
    assert distinct.tolist() == expected.tolist()
    assert index.tolist() == inverse.ravel().tolist()
    assert (distinct[index] == values.ravel()).all()


def test_lookup_finds_each_query_in_its_row():
    rng = np.random.default_rng(1)
    rows, width = 5, 8
    values = np.zeros((rows, width), np.int64)
    valid = np.zeros((rows, width), bool)
    for r in range(rows):  # an ascending valid prefix per row
        n = int(rng.integers(0, width + 1))
        values[r, :n] = np.sort(rng.choice(20, n, replace=False))
        valid[r, :n] = True
    queries = rng.integers(0, 20, (rows, 6))
    pos, found = lookup(values, valid, queries)
    for r in range(rows):
        row = values[r, valid[r]].tolist()
        for m, q in enumerate(queries[r].tolist()):
            assert found[r, m] == (q in row)
            if found[r, m]:
                assert pos[r, m] == row.index(q)


def test_used_width_is_one_past_the_last_valid_column():
    valid = np.zeros((3, 6), bool)
    assert used_width(valid) == 0
    valid[1, 2] = valid[2, 4] = True
    assert used_width(valid) == 5

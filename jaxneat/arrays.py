"""Small vectorised array helpers shared by the evolution modules: per-row sorted lookups, lean unique,
positions within groups."""

from __future__ import annotations

import numpy as np

EMPTY_KEY = (1 << 31) - 1  # larger than any node id or innovation number (int32)


def row_keys(values: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """int64 keys ``row << 32 | value`` ((R, M) -> (R, M)); empty slots get a key after every valid one.

    Rows whose valid values are ascending and form a prefix give keys sorted over the whole array, so one
    ``np.searchsorted`` looks values up in every row at once.
    """
    rows = np.arange(values.shape[0], dtype=np.int64)[:, None] << 32
    return rows | np.where(valid, values, EMPTY_KEY).astype(np.int64)


def lookup(sorted_values: np.ndarray, sorted_valid: np.ndarray, queries: np.ndarray,
           query_rows: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Position of each query in its row of ``sorted_values`` (valid prefix, ascending), and whether found.

    ``queries`` is (R, M) (row r searches row r), or 1-D together with ``query_rows``. Positions of missing
    queries are clipped into the row and must be masked by ``found``.
    """
    width = max(used_width(sorted_valid), 1)  # valid slots are a prefix: the empty tail holds nothing to find
    keys = row_keys(sorted_values[:, :width], sorted_valid[:, :width]).ravel()
    if query_rows is None:
        query_rows = np.broadcast_to(np.arange(queries.shape[0])[:, None], queries.shape)
    q = (query_rows.astype(np.int64) << 32) | queries.astype(np.int64)
    pos = np.minimum(np.searchsorted(keys, q), keys.size - 1)
    found = keys[pos] == q
    return (pos - query_rows.astype(np.int64) * width).clip(0, width - 1), found


def used_width(valid: np.ndarray) -> int:
    """1 + the last slot (column) that is valid in any row of ``valid`` (R, M); 0 if none: the slots past it
    are empty in every row, so work on ``[:, :used_width(valid)]`` sees every gene."""
    return int(valid.shape[1] - np.argmax(valid.any(axis=0)[::-1])) if valid.any() else 0


def unique(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sorted unique values and, for every value, the index of its unique value (a lean ``np.unique``)."""
    values = np.asarray(values).reshape(-1)
    order = np.argsort(values, kind="stable")
    ordered = values[order]
    first = run_starts(ordered)
    inverse = np.empty(values.size, np.int64)
    inverse[order] = np.cumsum(first) - 1
    return ordered[first], inverse


def run_starts(values: np.ndarray) -> np.ndarray:
    """Mask of the elements of ``values`` (1-D) that start a run of equal values: the first, and each that
    differs from the one before."""
    first = np.ones(values.size, bool)
    first[1:] = values[1:] != values[:-1]
    return first


def group_ranks(counts: np.ndarray) -> np.ndarray:
    """0, 1, ..., counts[0]-1, 0, 1, ..., counts[1]-1, ...: the position of each item within its group."""
    starts = np.cumsum(counts) - counts
    return np.arange(int(counts.sum())) - np.repeat(starts, counts)


def rank_in_groups(group: np.ndarray, key: np.ndarray | None = None) -> np.ndarray:
    """0-based rank of each element among the elements of its group (groups in any order), ordered by ``key``
    (default: position; equal keys by position)."""
    group = np.asarray(group)
    order = np.lexsort((np.arange(len(group)) if key is None else key, group))
    _, counts = np.unique(group[order], return_counts=True)  # group[order] is sorted: counts in that order
    rank = np.empty(len(group), np.int64)
    rank[order] = group_ranks(counts)
    return rank

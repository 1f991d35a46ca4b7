"""A sweep divided among processes (experiments.shares): every run in exactly one share, done-files, and
waiting for them with a timeout that names what is missing."""

import pytest

from experiments.shares import Share, SharesIncomplete, check_coordinator, done, mark_done, wait_for_shares


def test_the_shares_cover_every_run_once():
    for total in (0, 1, 5, 12):
        for count in (1, 2, 3, 7):
            runs = [run for index in range(count) for run in Share(index, count).runs(total)]
            assert sorted(runs) == list(range(total))
    assert Share(1, 3).runs(8) == [1, 4, 7]


def test_bad_shares_and_coordinators_are_errors():
    with pytest.raises(ValueError, match="--process-id: expected an integer in 0 .. 1, got 2"):
        Share(2, 2)
    with pytest.raises(ValueError, match="--num-processes"):
        Share(0, 0)
    assert check_coordinator("10.0.0.1:12345") == "10.0.0.1:12345"
    for bad in ("10.0.0.1", ":12345", "host:0", "host:port", "host:70000"):
        with pytest.raises(ValueError, match="--coordinator: expected HOST:PORT"):
            check_coordinator(bad)


def test_waiting_returns_every_share_or_names_the_missing_ones(tmp_path):
    said = []
    mark_done(tmp_path, Share(0, 3), {"runs": [0, 3]})
    mark_done(tmp_path, Share(2, 3), {"runs": [2]})
    assert done(tmp_path, Share(1, 3)) is None
    with pytest.raises(SharesIncomplete, match=r"process\(es\) \[1\] were not done after 0.05 s .*process 1: "
                                               r"resume 1"):
        wait_for_shares(tmp_path, 3, 0.05, said.append, lambda i: f"resume {i}", poll_s=0.01)
    assert said == ["waiting for the shares of process(es) [1] (up to 0.05 s)"]
    mark_done(tmp_path, Share(1, 3), {"runs": [1]})
    found = wait_for_shares(tmp_path, 3, 0.05, said.append, str, poll_s=0.01)
    assert [f["runs"] for f in found] == [[0, 3], [1], [2]] and [f["process"] for f in found] == [0, 1, 2]

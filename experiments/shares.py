"""A sweep divided among processes that share one run folder (a shared file system, as on a cluster).

Process i of N takes the runs i, i + N, i + 2N, ... of the sweep's plan. Table I (``experiments.table1``)
runs them as one batch in a folder of their own, ``shares/processI/`` below the run folder (its own
checkpoints and log, so a lost process is restarted alone with ``--resume`` and the same flags), and writes
``shares/processI/done.json`` when the share is complete; a reach run over seeds (``experiments.seeds``)
gives process i the seeds i, i + N, ..., each already a complete run folder of its own. Process 0 then
waits for every share and merges them into the run folder. The processes exchange nothing else: no
connection between them is needed, and none is made (``--distributed`` joins the cluster only to learn the
process count and index from it, then leaves).
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import time
from collections.abc import Callable

import jax

from jaxneat.distributed import initialize
from jaxneat.genome_io import write_atomically

SHARES_DIR = "shares"
DONE_FILE = "done.json"


class SharesIncomplete(RuntimeError):
    """Some processes' shares were not done in time (the message names them and how to finish them)."""


@dataclasses.dataclass(frozen=True)
class Share:
    """Process ``index`` of ``count``; ``wait_s``: how long to wait for another process's files."""

    index: int = 0
    count: int = 1
    wait_s: float = 3600.0

    def __post_init__(self):
        if not (isinstance(self.count, int) and self.count >= 1):
            raise ValueError(f"--num-processes: expected a positive integer, got {self.count!r}")
        if not (isinstance(self.index, int) and 0 <= self.index < self.count):
            raise ValueError(f"--process-id: expected an integer in 0 .. {self.count - 1}, got {self.index!r}")

    def runs(self, total: int) -> list[int]:
        """This process's runs among ``total`` (indices into the sweep's plan)."""
        return list(range(self.index, total, self.count))

    def folder(self, run_folder) -> pathlib.Path:
        return pathlib.Path(run_folder) / SHARES_DIR / f"process{self.index}"


def check_coordinator(address: str) -> str:
    """``address`` if it is HOST:PORT (PORT 1 .. 65535), else a ValueError naming it."""
    host, _, port = address.rpartition(":")
    if not host or not port.isdigit() or not 1 <= int(port) <= 65535:
        raise ValueError(f"--coordinator: expected HOST:PORT (e.g. 10.0.0.1:12345), got {address!r}")
    return address


def detected_share() -> Share:
    """This process's place in the cluster JAX detects (SLURM, Open MPI, ...): joins it to read the process
    count and index, then leaves it, so that the processes stay independent afterwards (one can fail and be
    restarted without stopping the others, which a joined cluster would)."""
    initialize()
    share = Share(jax.process_index(), jax.process_count())
    jax.distributed.shutdown()
    return share


def mark_done(run_folder, share: Share, summary: dict) -> None:
    """Write the share's done-file (atomically): ``summary`` with the share's place."""
    payload = {"process": share.index, "num_processes": share.count, **summary}
    share.folder(run_folder).mkdir(parents=True, exist_ok=True)
    write_atomically(share.folder(run_folder) / DONE_FILE, json.dumps(payload, indent=1).encode())


def done(run_folder, share: Share) -> dict | None:
    path = share.folder(run_folder) / DONE_FILE
    return json.loads(path.read_text()) if path.exists() else None


def poll(check: Callable[[], object], timeout_s: float, poll_s: float = 2.0):
    """``check()``'s first value that is not None, trying every ``poll_s`` seconds; None after ``timeout_s``."""
    start = time.monotonic()
    while (value := check()) is None:
        if time.monotonic() - start >= timeout_s:
            return None
        time.sleep(poll_s)
    return value


def wait_for_shares(run_folder, count: int, timeout_s: float, say: Callable[[str], None],
                    resume_command: Callable[[int], str], poll_s: float = 2.0) -> list[dict]:
    """Every share's done-file contents (in process order), once all exist; ``SharesIncomplete`` after
    ``timeout_s`` seconds without them, naming the missing processes and the command that finishes each."""
    missing = lambda: [i for i in range(count) if done(run_folder, Share(i, count)) is None]
    if missing():
        say(f"waiting for the shares of process(es) {missing()} (up to {timeout_s:g} s)")
    if poll(lambda: None if missing() else True, timeout_s, poll_s) is None:
        commands = "; ".join(f"process {i}: {resume_command(i)}" for i in missing())
        raise SharesIncomplete(f"the shares of process(es) {missing()} were not done after {timeout_s:g} s "
                               f"(no {SHARES_DIR}/processI/{DONE_FILE}); finish them ({commands}), then "
                               f"rerun process 0 with --resume to merge")
    return [done(run_folder, Share(i, count)) for i in range(count)]

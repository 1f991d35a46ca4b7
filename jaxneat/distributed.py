"""Many processes (hosts) as one set of devices: joining them with ``jax.distributed`` and keeping their
replicated host sides in agreement.

A population evaluated across processes (``jaxneat.batch.NEATBatch`` over ``jax.devices()``, which after
``initialize`` are every process's devices) is split along the genome axis; every process compiles and
evaluates only the shards on its own devices, and the outputs are gathered back to every process. The host
side (``NEAT.tell``: selection, crossover, mutation, speciation) is not divided: every process runs the same
NumPy code from the same seed on the same gathered fitness, so every process holds the same next
generation without any state being sent. That holds only while the host arithmetic is the same everywhere
(the same NumPy build on the same kind of CPU: NumPy picks SIMD kernels by CPU, and a last-bit difference in
a compatibility distance changes a species), so after every generation each process hashes its host state
(``host_digest``) and the digests are compared (``check_agreement``); a difference stops every process with
an error naming the generation, rather than letting the processes evolve different populations that they
believe are one.

Why replicated rather than reproduction on process 0 and a broadcast: the replicated host costs one
16-byte gather per generation instead of sending the whole next population (and it needs no second code
path for the receiving processes); process 0's reproduction is on the critical path either way
(``experiments/bench/distributed.py`` measures both, docs/distributed.md).
"""

from __future__ import annotations

import hashlib
import json
import socket
from collections.abc import Sequence

import jax
import numpy as np
from jax.experimental import multihost_utils

from jaxneat.state import NEATState

DIGEST_WORDS = 4  # 16 bytes of BLAKE2b: an accidental match of two different states is out of the question


class DivergenceError(RuntimeError):
    """The processes' replicated host states differ: they no longer evolve one population."""


def initialize(coordinator_address: str | None = None, num_processes: int | None = None,
               process_id: int | None = None, initialization_timeout_s: int = 300) -> None:
    """Join this process to the others: ``jax.distributed.initialize`` with CPU collectives over gloo (the
    CPU backend has no collectives across processes otherwise; the setting is ignored by accelerators).

    Give all three of ``coordinator_address`` ("host:port" of process 0), ``num_processes`` and
    ``process_id``, or none of them for JAX's own cluster detection (SLURM, Open MPI, cloud TPU ...). Must
    be called before any JAX computation in the process."""
    given = [coordinator_address is not None, num_processes is not None, process_id is not None]
    if any(given) and not all(given):
        raise ValueError("distributed: give coordinator_address, num_processes and process_id together, or "
                         "none of them for JAX's cluster auto-detection")
    if num_processes is not None and not (isinstance(num_processes, int) and num_processes >= 1):
        raise ValueError(f"num_processes: expected a positive integer, got {num_processes!r}")
    if process_id is not None and not (isinstance(process_id, int) and 0 <= process_id < num_processes):
        raise ValueError(f"process_id: expected an integer in 0 .. {num_processes - 1}, got {process_id!r}")
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.distributed.initialize(coordinator_address=coordinator_address, num_processes=num_processes,
                               process_id=process_id, initialization_timeout=initialization_timeout_s)


def spans_processes(devices: Sequence) -> bool:
    """Whether ``devices`` include another process's devices (then their arrays are not all addressable)."""
    return any(device.process_index != jax.process_index() for device in devices)


def host_digest(states: Sequence[NEATState], fitness: Sequence) -> np.ndarray:
    """A (DIGEST_WORDS,) uint32 hash of what every process must agree on after a generation: the fitness it
    was given and the states it made (population arrays, species membership, random generator state,
    generation). About 1 ms per megabyte of population arrays."""
    h = hashlib.blake2b(digest_size=4 * DIGEST_WORDS)
    for values in fitness:
        h.update(np.ascontiguousarray(values, np.float64).tobytes())
    for state in states:
        h.update(json.dumps([state.generation, state.rng_state], sort_keys=True).encode())
        h.update(np.ascontiguousarray(state.member_species).tobytes())
        for name, array in sorted(state.population.arrays().items()):
            h.update(name.encode())
            h.update(np.ascontiguousarray(array).tobytes())
    return np.frombuffer(h.digest(), np.uint32).copy()


def check_agreement(generation: int, digest: np.ndarray) -> None:
    """Gather every process's ``digest`` and raise ``DivergenceError`` on every process if any differs from
    process 0's (so no process waits forever for others that stopped)."""
    gathered = np.asarray(multihost_utils.process_allgather(np.asarray(digest, np.uint32)))
    differing = [int(p) for p in np.flatnonzero((gathered != gathered[0]).any(axis=1))]
    if differing:
        raise DivergenceError(
            f"generation {generation}: the host state of process(es) {differing} differs from process 0's "
            f"(fitness or reproduction not the same on every process; the same NumPy build on the same kind "
            f"of CPU is needed for a replicated host)")


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port free on ``host`` now, for a coordinator of processes on one machine (the system picks it;
    another program could take it before the coordinator binds it, which then fails with an error)."""
    with socket.socket() as probe:
        probe.bind((host, 0))
        return probe.getsockname()[1]

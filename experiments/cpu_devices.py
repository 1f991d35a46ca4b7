"""One XLA CPU device per core for the command line, so that a population's closed-loop fitness runs on all
cores at once.

XLA:CPU spreads one program over the cores only inside large operations, and the closed loop is thousands of
small ones (a control step of a population is arrays of a few thousand arms): on 2 cores one program runs
no faster than on one core. With one device per core, `experiments.control.run_reaches_population` gives
each device its own share of the population, as one program per device, and the programs run side by side
(docs/results.md, "Both cores for the closed loop"). Computations that do not split run on the first device.

JAX's own settings win: `JAX_NUM_CPU_DEVICES=1` keeps one device (as before), and so does an
`XLA_FLAGS` with `--xla_force_host_platform_device_count`. A process that has already run JAX (the command
line called from Python, e.g. by the tests) keeps the devices it has.
"""

from __future__ import annotations

import os

import jax

ENV = "JAX_NUM_CPU_DEVICES"
XLA_FLAG = "xla_force_host_platform_device_count"


def usable_cores() -> int:
    """The CPU cores this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def configure(environ=os.environ) -> int | None:
    """Ask JAX for one CPU device per usable core, unless the environment chose, or JAX already started
    (then nothing changes). Returns the number asked for, or None."""
    if ENV in environ or XLA_FLAG in environ.get("XLA_FLAGS", ""):
        return None
    cores = usable_cores()
    try:
        jax.config.update("jax_num_cpu_devices", cores)
    except RuntimeError:  # JAX has run in this process: its devices are fixed
        return None
    return cores

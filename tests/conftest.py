"""Fixtures shared by the float64 arm tests (a module opts in with
``pytestmark = pytest.mark.usefixtures("float64_enabled")``), and the versions line every test run ends with.
The command line's persistent compilation cache is off for the tests (also in their subprocesses), so they
never write to the user's cache directory."""

import os

os.environ["JAXNEAT_ARM_COMPILE_CACHE"] = "0"

import platform  # noqa: E402

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import jaxlib  # noqa: E402
import matplotlib  # noqa: E402
import numpy as np  # noqa: E402
import optax  # noqa: E402
import pytest  # noqa: E402

import jaxarm as ja  # noqa: E402


@pytest.fixture(scope="module")
def float64_enabled():
    with jax.enable_x64(True):
        yield


@pytest.fixture(scope="module")
def p64(float64_enabled):
    return ja.default_params(jnp.float64)


def pytest_terminal_summary(terminalreporter):
    """Name what the tests ran on: results are bit-exact only for the same CPU kind and versions (README)."""
    versions = ", ".join(f"{module.__name__} {module.__version__}" for module in (jax, jaxlib, np, optax, matplotlib))
    terminalreporter.write_line(f"ran on {cpu_model()} with python {platform.python_version()}, {versions}")


def cpu_model() -> str:
    """The CPU's model name and its widest vector extension (XLA:CPU picks kernels by it)."""
    try:
        with open("/proc/cpuinfo") as info:
            lines = info.read().splitlines()
    except OSError:
        return platform.processor() or platform.machine()
    field = lambda name: next((line.split(":", 1)[1].strip() for line in lines if line.startswith(name)), "")
    flags = field("flags").split()
    vector = next((name for flag, name in (("amx_tile", "AMX"), ("avx512f", "AVX-512"), ("avx2", "AVX2"))
                   if flag in flags), "no AVX2")
    return f"{field('model name') or platform.machine()} ({vector})"

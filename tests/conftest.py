"""Fixtures shared by the float64 arm tests (a module opts in with
``pytestmark = pytest.mark.usefixtures("float64_enabled")``), the versions line every test run ends with, and
the session's compilation cache.

The tests, their xdist workers and the command-line subprocesses they start share one persistent JAX
compilation cache, made for the session and removed after it (never the user's cache directory): a program
that one test compiled is loaded, not compiled again, by the next test that builds it, as a user's repeated
commands do. A cached program is the executable the compile made, so results are the same bits."""

import os
import shutil
import tempfile

SESSION_CACHE = "JAXNEAT_ARM_TEST_SESSION_CACHE"
MADE_THE_CACHE = SESSION_CACHE not in os.environ  # the first process of the session; xdist's workers inherit it
if MADE_THE_CACHE:
    os.environ[SESSION_CACHE] = tempfile.mkdtemp(prefix="jaxneat-arm-test-cache-")
os.environ["JAXNEAT_ARM_COMPILE_CACHE"] = os.environ[SESSION_CACHE]  # for the command line in subprocesses

import platform  # noqa: E402

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import jaxlib  # noqa: E402
import matplotlib  # noqa: E402
import numpy as np  # noqa: E402
import optax  # noqa: E402
import pytest  # noqa: E402

import jaxarm as ja  # noqa: E402

jax.config.update("jax_compilation_cache_dir", os.environ[SESSION_CACHE])
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)


def pytest_unconfigure(config):
    if MADE_THE_CACHE:
        shutil.rmtree(os.environ[SESSION_CACHE], ignore_errors=True)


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

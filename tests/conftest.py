"""Fixtures shared by the float64 arm tests (a module opts in with
``pytestmark = pytest.mark.usefixtures("float64_enabled")``). The command line's persistent compilation cache
is off for the tests (also in their subprocesses), so they never write to the user's cache directory."""

import os

os.environ["JAXNEAT_ARM_COMPILE_CACHE"] = "0"

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import pytest  # noqa: E402

import jaxarm as ja  # noqa: E402


@pytest.fixture(scope="module")
def float64_enabled():
    with jax.enable_x64(True):
        yield


@pytest.fixture(scope="module")
def p64(float64_enabled):
    return ja.default_params(jnp.float64)

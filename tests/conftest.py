"""Fixtures shared by the float64 arm tests (a module opts in with
``pytestmark = pytest.mark.usefixtures("float64_enabled")``)."""

import jax
import jax.numpy as jnp
import pytest

import jaxarm as ja


@pytest.fixture(scope="module")
def float64_enabled():
    with jax.enable_x64(True):
        yield


@pytest.fixture(scope="module")
def p64(float64_enabled):
    return ja.default_params(jnp.float64)

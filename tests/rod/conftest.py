"""Shared helpers for the rod tests: one jitted simulate, reference material constants."""

import jax
import numpy as np
import pytest

from jaxiil.rod.step import simulate

# the reference soft arm of the benchmark (issue 2)
RHO = 1100.0
RADIUS = 0.012
AREA = np.pi * RADIUS**2
SECOND_MOMENT = AREA**2 / (4.0 * np.pi)

run = jax.jit(simulate, static_argnums=(2, 3))


@pytest.fixture
def x64():
    with jax.enable_x64(True):
        yield

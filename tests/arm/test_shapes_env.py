"""A generalisation shape (the box: five cylinders) through the whole env: pushed, touched."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxiil.arm import config as arm_config
from jaxiil.arm import env as arm_env

from .conftest import TEST_CONFIG
from .helpers import with_object


def test_a_box_is_touched_pushed_and_tracked_by_the_env():
    cfg = arm_config.from_dict(arm_config.merge(TEST_CONFIG, {"object": {"shape": "box"}}))
    env = arm_env.make_env(cfg)
    params = with_object(env.default_params, radius=0.035, height=0.14, mass=0.1, at=(0.085, 0.0))
    key = jax.random.PRNGKey(0)
    step = jax.jit(env.step)
    _, s = jax.jit(env.reset)(key, params)
    assert s.body.parts.radius.shape == (5,)
    x0 = np.asarray(s.obj.position)
    touched = []
    for _ in range(5):
        _, s, _, _, _, info = step(key, s, jnp.array([-1.0, -1.0, 1.0, 0.0]), params)
        assert not bool(info["blowup"])
        touched.append(bool(info["encounter"]))
    assert touched[-1] and not touched[0]
    moved = np.asarray(info["object_position"]) - x0
    assert moved[0] > 0.01  # pushed along +x by the arm
    assert np.all(np.isfinite(np.asarray(info["contact_force"])))

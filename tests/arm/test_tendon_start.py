"""Where a tendon's routing begins (tendons.start) and the finger routing, against statics.

A tendon on the centreline carries its tension but no moment (m = T u x r with r = 0), so above
its start the arm stays straight; below, routed at offset rho, it bends with curvature
kappa = T rho / (E I) towards the tendon (Rucker & Webster 2011, as in test_tendons.py).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from jaxiil import rod
from jaxiil.arm import config as arm_config
from jaxiil.arm import tendons as td
from jaxiil.errors import InputError

from .test_tendons import EI, RHO_T, L, _rod, _settle

N = 20


def test_routing_offsets_are_zero_above_start_and_unchanged_below():
    full, anchor_full = td.routing_offsets("helix", N, L, RHO_T, 0.5, 10.0)
    part, anchor_part = td.routing_offsets("helix", N, L, RHO_T, 0.5, 10.0, start=0.4)
    centres = (np.arange(N) + 0.5) / N
    above = centres < 0.4
    np.testing.assert_array_equal(part[:, :, above], 0.0)
    np.testing.assert_array_equal(part[:, :, ~above], full[:, :, ~above])
    np.testing.assert_array_equal(anchor_part, 0.0)  # the spool exits on the centreline
    # start 0 is the routing as it always was, anchors included
    same, anchor_same = td.routing_offsets("helix", N, L, RHO_T, 0.5, 10.0, start=0.0)
    np.testing.assert_array_equal(same, full)
    np.testing.assert_array_equal(anchor_same, anchor_full)


def _bend_below(start, tension=0.2):
    """Settled arm (no gravity) under a straight tendon at +d1 that starts at `start`."""
    off, anc = td.routing_offsets("straight", N, L, RHO_T, 0.0, 0.0, start=start)
    off, anc = jnp.asarray(off, jnp.float32), jnp.asarray(anc, jnp.float32)
    _, straight = _rod(N)
    base = rod.base_at_rest(straight)
    rest = td.path_lengths(straight, off, anc, base.position, base.directors)
    _, kappa, _ = _settle(
        N,
        off,
        anc,
        jnp.asarray([tension, 0.0], jnp.float32),
        jnp.asarray(False),
        jnp.zeros(2, jnp.float32),
        rest,
        jnp.asarray(1.0e4, jnp.float32),
    )
    return np.asarray(kappa)


def test_a_tendon_starting_at_s0_leaves_the_arm_straight_above_and_bends_it_below():
    start, tension = 0.5, 0.2
    kappa = _bend_below(start, tension)
    predicted = tension * RHO_T / EI
    # curvature lives on the n - 1 interior nodes, node i between elements i and i + 1
    nodes = np.arange(1, N) / N
    first_routed = int(np.ceil(start * N - 0.5))  # first element whose centre is below s0
    above = np.arange(1, N) < first_routed  # both neighbours on the centreline
    below = np.arange(1, N) > first_routed  # both neighbours routed
    assert above.sum() >= 8 and below.sum() >= 8
    np.testing.assert_allclose(kappa[1, above], 0.0, atol=1e-3 * predicted)
    np.testing.assert_allclose(kappa[1, below], predicted, rtol=0.01)
    np.testing.assert_allclose(kappa[[0, 2]], 0.0, atol=1e-3 * predicted)
    # at the node where the tendon leaves the centreline it crosses at half the offset
    transition = kappa[1, first_routed - 1]
    assert 0.3 * predicted < transition < 0.7 * predicted, (nodes[first_routed - 1], transition)


def test_the_same_tendon_routed_from_the_base_bends_the_whole_arm():
    kappa = _bend_below(0.0)
    np.testing.assert_allclose(kappa[1], 0.2 * RHO_T / EI, rtol=0.01)


def rho_along(axis, count):
    """rho along material axis d1 (0) or d2 (1) at `count` elements, (3, count)."""
    return np.outer(np.eye(3)[axis] * RHO_T, np.ones(count))


def test_finger_routing_bends_the_elbow_with_tendon_1_and_curls_the_finger_with_tendon_2():
    start, split = 0.1, 0.5
    off, anc = td.routing_offsets("finger", N, L, RHO_T, 0.0, 0.0, start=start, split=split)
    centres = (np.arange(N) + 0.5) / N
    elbow = (centres >= start) & (centres < split)
    finger = centres >= split
    np.testing.assert_allclose(
        off[0][:, elbow], np.outer([RHO_T, 0.0, 0.0], np.ones(elbow.sum())), atol=1e-12
    )
    np.testing.assert_array_equal(off[0][:, ~elbow], 0.0)
    np.testing.assert_allclose(off[1][:, finger], rho_along(1, finger.sum()), atol=1e-12)
    np.testing.assert_array_equal(off[1][:, ~finger], 0.0)
    np.testing.assert_array_equal(anc, 0.0)
    # statics: tendon 1 bends about d2 on the elbow only, tendon 2 about d1 on the finger only
    _, straight = _rod(N)
    base = rod.base_at_rest(straight)
    o, a = jnp.asarray(off, jnp.float32), jnp.asarray(anc, jnp.float32)
    rest = td.path_lengths(straight, o, a, base.position, base.directors)
    inner = np.arange(1, N)
    for k, comp, region, sign in ((0, 1, elbow, 1.0), (1, 0, finger, -1.0)):
        tension = np.zeros(2, np.float32)
        tension[k] = 0.2
        _, kappa, _ = _settle(
            N, o, a, jnp.asarray(tension), jnp.asarray(False), jnp.zeros(2), rest, 1.0e4
        )
        kappa = np.asarray(kappa)
        both = region[inner - 1] & region[inner]
        neither = ~region[inner - 1] & ~region[inner]
        predicted = sign * 0.2 * RHO_T / EI
        np.testing.assert_allclose(kappa[comp, both], predicted, rtol=0.01)
        np.testing.assert_allclose(kappa[comp, neither], 0.0, atol=1e-3 * abs(predicted))
        np.testing.assert_allclose(kappa[1 - comp], 0.0, atol=1e-3 * abs(predicted))


def test_bad_start_and_split_are_refused_with_the_key_named():
    with pytest.raises(InputError, match="tendons.start"):
        arm_config.from_dict({"tendons": {"start": 1.0}})
    with pytest.raises(InputError, match="tendons.split"):
        arm_config.from_dict({"tendons": {"routing": "finger", "start": 0.4, "split": 0.3}})
    with pytest.raises(ValueError, match="split"):
        td.routing_offsets("finger", N, L, RHO_T, 0.0, 0.0, start=0.1)  # split not forwarded
    cfg = arm_config.from_dict({"tendons": {"routing": "finger", "start": 0.1, "split": 0.3}})
    off, _ = td.routing_of(cfg.tendons, N, L)
    assert np.all(off[0][:, : int(0.1 * N)] == 0.0) and np.any(off[1] != 0.0)

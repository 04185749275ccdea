"""The numpy policy against flax.linen: same GRU cells, MLP head and tanh-squashed mean."""

import numpy as np
import pytest

jax = pytest.importorskip("jax")
jnp = jax.numpy
nn = pytest.importorskip("flax.linen")

from jaxiil.deploy.policy import NumpyPolicy  # noqa: E402
from jaxiil.deploy.policy_format import write_policy_npz  # noqa: E402
from jaxiil.errors import InputError  # noqa: E402

OBS, ACT = 36, 4
TOL = 1e-5  # float32 on both sides; the same operations in a slightly different order

_FLAX_ACT = {"relu": nn.relu, "tanh": nn.tanh, "elu": nn.elu, "silu": nn.silu, "gelu": nn.gelu}


class _Stack(nn.Module):
    sizes: tuple

    @nn.compact
    def __call__(self, carry, x):
        new = []
        for i, size in enumerate(self.sizes):
            h, x = nn.GRUCell(features=size, name=f"gru{i}")(carry[i], x)
            new.append(h)
        return tuple(new), x


class _Actor(nn.Module):
    """A reference policy in flax: optional residual mapper, GRU stack, MLP, mean and log-std."""

    gru: tuple
    mlp: tuple
    act: str
    mapper: tuple | None
    prev_action: bool

    @nn.compact
    def __call__(self, carry, obs, offset, scale):
        actor_h, mapper_h, last_a = carry
        if self.mapper is not None:
            mapper_h, m = _Stack(self.mapper, name="mapper")(mapper_h, obs)
            obs = obs + nn.Dense(OBS, name="mapper_out")(m)
        x = (obs - offset) * scale
        if self.prev_action:
            x = jnp.concatenate([x, last_a])
        actor_h, x = _Stack(self.gru, name="actor")(actor_h, x)
        for j, width in enumerate(self.mlp):
            x = _FLAX_ACT[self.act](nn.Dense(width, name=f"mlp{j}")(x))
        a = jnp.tanh(nn.Dense(ACT, name="mean")(x))
        nn.Dense(ACT, name="log_std")(x)
        return (actor_h, mapper_h, a), a


def _gru_arrays(prefix, p):
    """flax GRUCell params -> the format's stacked (r, z, n) arrays."""
    return {
        f"{prefix}/w_x": np.concatenate([p[g]["kernel"] for g in ("ir", "iz", "in")], axis=1),
        f"{prefix}/b_x": np.concatenate([p[g]["bias"] for g in ("ir", "iz", "in")]),
        f"{prefix}/w_h": np.concatenate([p[g]["kernel"] for g in ("hr", "hz", "hn")], axis=1),
        f"{prefix}/b_hn": np.asarray(p["hn"]["bias"]),
    }


def _export(params, gru, mlp, mapper, offset, scale):
    arrays = {"obs_offset": offset, "obs_scale": scale}
    for i in range(len(gru)):
        arrays.update(_gru_arrays(f"actor/gru{i}", params["actor"][f"gru{i}"]))
    for j in range(len(mlp)):
        arrays[f"actor/mlp{j}/w"] = params[f"mlp{j}"]["kernel"]
        arrays[f"actor/mlp{j}/b"] = params[f"mlp{j}"]["bias"]
    for head in ("mean", "log_std"):
        arrays[f"actor/{head}/w"] = params[head]["kernel"]
        arrays[f"actor/{head}/b"] = params[head]["bias"]
    if mapper is not None:
        for i in range(len(mapper)):
            arrays.update(_gru_arrays(f"mapper/gru{i}", params["mapper"][f"gru{i}"]))
        arrays["mapper/out/w"] = params["mapper_out"]["kernel"]
        arrays["mapper/out/b"] = params["mapper_out"]["bias"]
    return {k: np.asarray(v, np.float32) for k, v in arrays.items()}


def _make(tmp_path, gru=(32, 24), mlp=(16,), act="relu", mapper=None, prev_action=False, seed=0):
    """A random flax reference, its exported npz, and a function running flax over a sequence."""
    model = _Actor(gru=gru, mlp=mlp, act=act, mapper=mapper, prev_action=prev_action)
    carry = (
        tuple(jnp.zeros(h) for h in gru),
        tuple(jnp.zeros(h) for h in (mapper or ())),
        jnp.zeros(ACT),
    )
    rng = np.random.default_rng(seed)
    offset = rng.normal(0, 0.1, OBS).astype(np.float32)
    scale = rng.uniform(0.5, 2.0, OBS).astype(np.float32)
    # only the parameter shapes are needed (eval_shape traces, compiles nothing); every parameter
    # is then drawn at random so that the biases, zero at flax's init, are exercised too
    shapes = jax.eval_shape(
        model.init, jax.random.PRNGKey(seed), carry, jnp.zeros(OBS), offset, scale
    )["params"]
    leaves, tree = jax.tree_util.tree_flatten(shapes)
    params = jax.tree_util.tree_unflatten(
        tree, [rng.normal(0, 0.4, np.shape(v)).astype(np.float32) for v in leaves]
    )
    header = {
        "obs_dim": OBS,
        "act_dim": ACT,
        "gru_sizes": list(gru),
        "mlp_hidden": list(mlp),
        "activation": act,
        "prev_action": prev_action,
        "mapper": None if mapper is None else {"gru_sizes": list(mapper), "residual": True},
        "control_hz": 1.0,
        "source": {"run": "test", "step": 0, "jaxiil": "0.1.0"},
    }
    path = write_policy_npz(
        tmp_path / "policy.npz", header, _export(params, gru, mlp, mapper, offset, scale)
    )

    @jax.jit
    def flax_run(obs_seq):
        def body(c, o):
            return model.apply({"params": params}, c, o, offset, scale)

        return jax.lax.scan(body, carry, obs_seq)[1]

    return path, flax_run


def _obs_seq(k, seed=1):
    # slowly varying inputs of the size of rotation-matrix entries, so the GRUs do not saturate
    rng = np.random.default_rng(seed)
    walk = np.cumsum(rng.normal(0, 0.1, (k, OBS)), axis=0)
    return np.sin(walk).astype(np.float32)


def test_matches_flax_two_layer_gru_over_1000_steps(tmp_path):
    path, flax_run = _make(tmp_path)
    obs = _obs_seq(1000)
    policy = NumpyPolicy.from_file(path)
    ours = policy.run(obs)
    ref = np.asarray(flax_run(obs))
    assert ours.shape == (1000, ACT) and ours.dtype == np.float32
    assert np.abs(ref).max() > 0.3  # the test is only meaningful if actions are not all near 0
    np.testing.assert_allclose(ours, ref, atol=TOL, rtol=0)


def test_matches_flax_with_mapper_and_previous_action(tmp_path):
    path, flax_run = _make(
        tmp_path, gru=(24, 16), mlp=(16, 8), act="tanh", mapper=(12,), prev_action=True, seed=3
    )
    obs = _obs_seq(1000, seed=4)
    policy = NumpyPolicy.from_file(path)
    assert policy.has_mapper
    np.testing.assert_allclose(policy.run(obs), np.asarray(flax_run(obs)), atol=TOL, rtol=0)


@pytest.mark.parametrize("act", ["elu", "silu", "gelu"])
def test_other_activations_match_flax(tmp_path, act):
    path, flax_run = _make(tmp_path, gru=(8, 8), mlp=(8,), act=act, seed=5)
    obs = _obs_seq(50, seed=6)
    np.testing.assert_allclose(
        NumpyPolicy.from_file(path).run(obs), np.asarray(flax_run(obs)), atol=TOL, rtol=0
    )


def test_step_equals_run_and_reset_restarts(tmp_path):
    path, _ = _make(tmp_path, gru=(8, 8), mlp=(), seed=7)
    obs = _obs_seq(20, seed=8)
    policy = NumpyPolicy.from_file(path)
    first = policy.run(obs)
    continued = policy.run(obs)
    assert not np.allclose(first, continued)  # the hidden state carried over
    policy.reset()
    stepped = np.stack([policy.step(o) for o in obs])
    np.testing.assert_array_equal(stepped, first)


def test_bad_observation_is_refused(tmp_path):
    path, _ = _make(tmp_path, gru=(8, 8), mlp=(), seed=9)
    policy = NumpyPolicy.from_file(path)
    with pytest.raises(InputError, match=r"shape \(35,\)"):
        policy.step(np.zeros(35))
    with pytest.raises(InputError, match="non-finite"):
        policy.step(np.full(36, np.nan))

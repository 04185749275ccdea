"""The fused CPU kernel (jaxiil.rod.native) against the JAX rod it mirrors.

The JAX `advance` is the reference because it is the code the physics tests validate (against
beam theory, energy conservation, PyElastica); here the kernel must reproduce it: to 1e-9 in
float64 (a transcription error in any term shows up at 1e-3 or worse after a thousand
substeps of a rod in contact), and in float32 as close to the float64 truth as the JAX
float32 run is. Its gradients are checked against central finite differences of the kernel's
own forward pass.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxiil.rod import (
    Cylinders,
    Loads,
    Planes,
    Scene,
    advance,
    base_at_rest,
    default_contact,
    native,
    stack_trees,
    straight_rod,
)
from jaxiil.rod.native import build

pytestmark = pytest.mark.skipif(
    not native.available(), reason=f"fused kernel unavailable: {native.unavailable_reason()}"
)

N_SUBSTEPS = 1000


def scene_and_state(i: int, *, rigid_clamp=False, free=False, loads=True, dtype=None):
    """Env i of a heterogeneous batch: a moving, turning clamp, a cylinder and the ground
    both touched, all four kinds of held load, stiffness and damping differing per env."""
    e = 1.0e6 * (1.0 + 0.05 * np.sin(i))
    params, state = straight_rod(
        20, 0.3, 0.012, 1100.0, e, e / 3, damping=1.0 + 0.5 * i % 3, dtype=dtype
    )
    dt = params.radius.dtype

    def arr(a):
        return jnp.asarray(a, dt)

    base = base_at_rest(state).replace(
        velocity=arr([0.01 * np.cos(i), 0.002, 0.0]), omega=arr([0.0, 0.03, 0.1 * np.sin(i)])
    )
    cylinders = Cylinders(
        center=arr([0.04 + 0.002 * np.sin(i), 0.0, -0.2]).reshape(3, 1),
        axis=arr([0.0, 0.0, 1.0]).reshape(3, 1),
        radius=arr([0.03]),
        half_length=arr([0.1]),
        friction=arr([0.5]),
        velocity=arr([0.0, 0.01, 0.0]).reshape(3, 1),
        omega=arr([0.0, 0.0, 0.2]).reshape(3, 1),
    )
    ground = Planes(
        point=arr([0.0, 0.0, -0.314]).reshape(3, 1),
        normal=arr([0.0, 0.0, 1.0]).reshape(3, 1),
        friction=arr([0.4]),
    )
    held = Loads()
    if loads:
        rng = np.random.default_rng(i)
        held = Loads(
            node_forces=arr(np.zeros((3, 21))).at[:, -1].set(arr([0.05, 0.0, 0.0])),
            element_forces=arr(0.01 * rng.standard_normal((3, 20))),
            element_torques=arr(1e-4 * rng.standard_normal((3, 20))),
            element_couples=arr(1e-4 * rng.standard_normal((3, 20))),
        )
    scene = Scene(
        params=params,
        dt=arr(1e-4),
        base=None if free else base,
        loads=held,
        cylinders=cylinders,
        planes=ground,
        contact=default_contact(),
        rigid_clamp=rigid_clamp,
    )
    return scene, state


def batch(size: int, **kw):
    pairs = [scene_and_state(i, **kw) for i in range(size)]
    return stack_trees([p[0] for p in pairs]), stack_trees([p[1] for p in pairs])


def run_both(scene, state, n=N_SUBSTEPS):
    ref = jax.jit(lambda sc, st: advance(sc, st, n))(scene, state)
    out = jax.jit(lambda sc, st: native.advance(sc, st, n))(scene, state)
    return ref, out


def assert_states_close(ref, out, rtol):
    for name in ("x", "v", "Q", "omega"):
        a, b = np.asarray(getattr(ref, name)), np.asarray(getattr(out, name))
        scale = np.max(np.abs(a))
        np.testing.assert_allclose(b, a, rtol=0, atol=rtol * scale, err_msg=name)
    np.testing.assert_array_equal(np.asarray(out.blown_up), np.asarray(ref.blown_up))
    np.testing.assert_allclose(np.asarray(out.t), np.asarray(ref.t), rtol=1e-12)


@pytest.mark.parametrize("rigid_clamp", [False, True])
def test_matches_jax_advance_in_float64_with_every_term(x64, rigid_clamp):
    # 19 envs: one full block of 8 lanes twice and a partial one
    scene, state = batch(19, rigid_clamp=rigid_clamp)
    (ref, ref_info), (out, info) = run_both(scene, state)
    assert_states_close(ref, out, 1e-9)
    # the contact was on at the end: the comparison covers it
    assert float(jnp.max(jnp.abs(ref_info.contact_forces))) > 0.01
    np.testing.assert_allclose(
        np.asarray(info.contact_forces), np.asarray(ref_info.contact_forces), atol=1e-8
    )
    for a, b in zip(info.cylinder_reaction, ref_info.cylinder_reaction, strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), atol=1e-8)


def test_free_rod_without_loads_and_a_single_unbatched_rod(x64):
    scene, state = scene_and_state(3, free=True, loads=False)
    (ref, _), (out, _) = run_both(scene, state, 400)
    assert out.x.shape == state.x.shape
    assert_states_close(ref, out, 1e-9)


def test_float32_is_as_close_to_float64_as_the_jax_float32_run():
    scene32, state32 = batch(5, dtype=jnp.float32)
    (ref32, _), (out32, _) = run_both(scene32, state32)
    with jax.enable_x64(True):
        scene64, state64 = batch(5, dtype=jnp.float64)
        truth = jax.jit(lambda sc, st: advance(sc, st, N_SUBSTEPS))(scene64, state64)[0]
        truth_x = np.asarray(truth.x)
    jax_err = np.max(np.abs(np.asarray(ref32.x) - truth_x))
    native_err = np.max(np.abs(np.asarray(out32.x) - truth_x))
    # both are float32 round-off amplified by the same dynamics: the same order, and far
    # inside the float32-vs-float64 budget of issue 2 (1e-3 of the 0.3 m rod)
    assert native_err < max(10 * jax_err, 1e-6)
    assert native_err < 1e-4 * 0.3


def test_threads_share_blocks_without_changing_the_result():
    scene, state = batch(40, dtype=jnp.float32)
    one = jax.jit(lambda sc, st: native.advance(sc, st, 200, threads=1))(scene, state)[0]
    two = jax.jit(lambda sc, st: native.advance(sc, st, 200, threads=3))(scene, state)[0]
    for name in ("x", "v", "Q", "omega"):
        np.testing.assert_array_equal(
            np.asarray(getattr(one, name)), np.asarray(getattr(two, name))
        )


def test_a_blow_up_in_one_env_is_flagged_and_spares_the_others(x64):
    scene, state = batch(10)
    # env 4's stiffness times 1e4: far beyond the stable limit of dt = 1e-4
    shear = scene.params.shear_stiffness.at[..., 4].multiply(1e4)
    scene = scene.replace(params=scene.params.replace(shear_stiffness=shear))
    (ref, _), (out, _) = run_both(scene, state, 300)
    flags = np.asarray(out.blown_up)
    assert flags[4] and flags.sum() == 1
    np.testing.assert_array_equal(flags, np.asarray(ref.blown_up))
    # the blown-up env is returned as it started; the others go on as in JAX
    np.testing.assert_array_equal(np.asarray(out.x[..., 4]), np.asarray(state.x[..., 4]))
    keep = np.arange(10) != 4
    np.testing.assert_allclose(
        np.asarray(out.x)[..., keep], np.asarray(ref.x)[..., keep], atol=1e-10
    )


def test_gradient_matches_finite_differences_of_the_kernel(x64):
    def tip(E, force):
        params, state = straight_rod(10, 0.3, 0.012, 1100.0, E, E / 3, damping=1.0)
        ground = Planes(
            point=jnp.asarray([[0.0], [0.0], [-0.305]]),
            normal=jnp.asarray([[0.0], [0.0], [1.0]]),
            friction=jnp.asarray([0.5]),
        )
        loads = Loads(node_forces=jnp.zeros((3, 11)).at[:, -1].set(force))
        scene = Scene(
            params=params,
            dt=jnp.asarray(1e-4),
            base=base_at_rest(state),
            loads=loads,
            planes=ground,
            contact=default_contact(),
        )
        # the tip's sideways position, which the tip force and the stiffness both move
        return native.advance(scene, state, 400)[0].x[0, -1]

    E0, f0 = jnp.asarray(1e6), jnp.asarray([0.02, -0.01, 0.0])
    dE, df = jax.jit(jax.grad(tip, argnums=(0, 1)))(E0, f0)
    f = jax.jit(tip)
    h = 1e-4 * 1e6
    fd_E = (f(E0 + h, f0) - f(E0 - h, f0)) / (2 * h)
    np.testing.assert_allclose(float(dE), float(fd_E), rtol=1e-4)
    step = jnp.asarray([1e-4, 0.0, 0.0])
    fd_f = (f(E0, f0 + step) - f(E0, f0 - step)) / 2e-4
    np.testing.assert_allclose(float(df[0]), float(fd_f), rtol=1e-4)
    assert abs(float(dE)) > 1e-14 and abs(float(df[0])) > 1e-4


def test_bad_requests_get_clear_errors(monkeypatch):
    scene, state = batch(2)
    with pytest.raises(ValueError, match="n_substeps must be at least 1"):
        native.advance(scene, state, 0)
    stacked = jax.tree.map(lambda a: a[..., None], state)
    with pytest.raises(ValueError, match="one batch axis"):
        native.advance(scene, stacked, 10)
    monkeypatch.setenv("JAXIIL_NATIVE", "0")
    build.build_library.cache_clear()
    try:
        with pytest.raises(build.NativeUnavailable, match="JAXIIL_NATIVE=0"):
            build.library_path()
    finally:
        monkeypatch.delenv("JAXIIL_NATIVE")
        build.build_library.cache_clear()


def test_rod_sim_scenario_runs_the_same_on_both_kernels(x64):
    from pathlib import Path

    from jaxiil.rod.command import simulate_scenario
    from jaxiil.rod.scenario import parse_scenario
    from jaxiil.yamlio import loads

    text = (Path(__file__).parents[2] / "experiments/scenarios/bending_arm.yaml").read_text()
    data = loads(text)
    data["sim"].update(duration=0.3, save_every=500)  # the arm curls onto the cylinder
    scenario = parse_scenario(data)
    xla, _ = simulate_scenario(scenario, kernel="xla")
    fused, _ = simulate_scenario(scenario, kernel="native")
    assert np.max(np.abs(xla["contact_forces"])) > 0.0
    for key in ("positions", "directors", "contact_forces"):
        np.testing.assert_allclose(fused[key], xla[key], rtol=0, atol=1e-9, err_msg=key)

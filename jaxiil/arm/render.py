"""`jaxiil render`: an episode of the blind-grasp env as a picture or an animation.

Top view (x, y) and side view (x, z) side by side: the arm's centreline, its IMUs, the
object's parts, the ground and the base's workspace; the title carries the time, phase, wrap
and object rise. A `.png` output is the last frame, a `.gif` the animation (Pillow writer).

    jaxiil render --policy raster --steps 50 --out episode.gif
    jaxiil render --config experiments/configs/arm_default.yaml --policy random --out end.png
"""

from __future__ import annotations

import argparse
from pathlib import Path

from jaxiil.atomic import atomic_path
from jaxiil.errors import InputError

POLICIES = ("raster", "random", "still")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of `jaxiil render`."""
    parser.add_argument("--config", help="arm config YAML (default: the built-in defaults)")
    parser.add_argument(
        "--policy",
        choices=POLICIES,
        default="raster",
        help="baseline to run: raster scan, uniform random, or still (default raster)",
    )
    parser.add_argument(
        "--steps",
        type=int,
        default=None,
        help="control steps to render (default: one whole episode)",
    )
    parser.add_argument("--seed", type=int, default=0, help="PRNG seed of the episode")
    parser.add_argument("--fps", type=float, default=10.0, help="frames per second of a .gif")
    parser.add_argument("--out", required=True, help="output .png (last frame) or .gif (animation)")


def record(env, params, key, policy, n_steps: int, step_fn=None, progress=None) -> dict:
    """Run a policy and keep what the pictures need, per control step (numpy arrays).

    Returns:
      dict with t (K,), arm (K, 3, n+1), imu (K, 3, 4), parts (K, 3, k) centres,
      axes (K, 3, k), radius (k,), half_length (k,), phase, wrap, rise (K,) each.
    """
    import jax
    import numpy as np

    from jaxiil.arm import objects

    step_fn = step_fn or jax.jit(env.step)
    k_reset, key = jax.random.split(key)
    _, state = env.reset(k_reset, params)
    idx = list(env.imu_elements)
    out = {k: [] for k in ("t", "arm", "imu", "parts", "axes", "phase", "wrap", "rise")}
    k_ep = 0
    for k in range(n_steps):
        key, k_act, k_step = jax.random.split(key, 3)
        action = policy(k_act, k_ep)
        _, new_state, _, term, trunc, info = step_fn(k_step, state, action, params)
        # draw the state before any auto-reset: the episode's own last frame
        shown = state if bool(term | trunc) else new_state
        x = np.asarray(shown.rod.x)
        centre, axis, _, _ = objects.world_cylinders(shown.body, shown.obj)
        out["t"].append((k + 1) * env.config.task.control_dt)
        out["arm"].append(x)
        out["imu"].append(0.5 * (x[:, idx] + x[:, [i + 1 for i in idx]]))
        out["parts"].append(np.asarray(centre))
        out["axes"].append(np.asarray(axis))
        out["phase"].append(int(info["phase"]))
        out["wrap"].append(float(info["wrap_angle"]))
        out["rise"].append(float(info["object_rise"]))
        k_ep = 0 if bool(term | trunc) else k_ep + 1
        state = new_state
        if progress is not None:
            progress.update(1)
    rec = {k: np.asarray(v) for k, v in out.items()}
    rec["radius"] = np.asarray(state.body.parts.radius)
    rec["half_length"] = np.asarray(state.body.parts.half_length)
    return rec


def _draw(fig, axes, rec, k, cfg):
    import numpy as np
    from matplotlib.patches import Circle, Polygon, Rectangle

    top, side = axes
    for ax in axes:
        ax.clear()
        ax.set_aspect("equal")
    bx, by = cfg.base.workspace_x, cfg.base.workspace_y
    top.add_patch(
        Rectangle((bx[0], by[0]), bx[1] - bx[0], by[1] - by[0], fill=False, ls="--", ec="0.6")
    )
    arm, imu_pts = rec["arm"][k], rec["imu"][k]
    for c, a, r, h in zip(
        rec["parts"][k].T, rec["axes"][k].T, rec["radius"], rec["half_length"], strict=True
    ):
        # top view: the part's footprint, drawn as its cross-section circle
        top.add_patch(Circle((c[0], c[1]), r, color="tab:orange", alpha=0.5))
        # side view: the silhouette in the x-z plane
        n = np.array([-a[2], a[0]])
        n = n / (np.linalg.norm(n) + 1e-12)
        ax2 = np.array([a[0], a[2]])
        c2 = np.array([c[0], c[2]])
        corners = [c2 + s * h * ax2 + t * r * n for s, t in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
        side.add_patch(Polygon(corners, color="tab:orange", alpha=0.5))
    top.plot(arm[0], arm[1], "-", color="tab:blue", lw=3)
    top.plot(imu_pts[0], imu_pts[1], "o", color="k", ms=4)
    side.plot(arm[0], arm[2], "-", color="tab:blue", lw=3)
    side.plot(imu_pts[0], imu_pts[2], "o", color="k", ms=4)
    side.axhline(0.0, color="0.3", lw=1)
    reach = cfg.arm.length
    top.set_xlim(bx[0] - reach, bx[1] + reach)
    top.set_ylim(by[0] - reach, by[1] + reach)
    side.set_xlim(bx[0] - reach, bx[1] + reach)
    side.set_ylim(-0.02, cfg.arm.base_height + cfg.task.lift_height + 0.05)
    top.set_title("top (x, y)")
    side.set_title("side (x, z)")
    fig.suptitle(
        f"t = {rec['t'][k]:.1f} s   phase {rec['phase'][k]}   "
        f"wrap {np.degrees(rec['wrap'][k]):.0f} deg   rise {100 * rec['rise'][k]:.1f} cm"
    )


def save(rec: dict, cfg, out: str | Path, fps: float = 10.0) -> Path:
    """Write the last frame (.png) or the animation (.gif) atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.animation import FuncAnimation, PillowWriter

    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in (".png", ".gif"):
        raise InputError(f"--out: {out.name}: use .png (last frame) or .gif (animation)")
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.5))
    try:
        with atomic_path(out, suffix) as tmp:
            if suffix == ".png":
                _draw(fig, axes, rec, len(rec["t"]) - 1, cfg)
                fig.savefig(tmp, dpi=100)
            else:
                anim = FuncAnimation(
                    fig, lambda k: _draw(fig, axes, rec, k, cfg), frames=len(rec["t"])
                )
                anim.save(tmp, writer=PillowWriter(fps=fps))
    finally:
        plt.close(fig)
    return out


def run(args: argparse.Namespace) -> int:
    """Simulate and render (see the module docstring)."""
    out = Path(args.out)
    if out.suffix.lower() not in (".png", ".gif"):
        raise InputError(f"--out: {out.name}: use .png (last frame) or .gif (animation)")
    if not out.parent.exists():
        raise InputError(f"--out: folder {out.parent} does not exist")
    if args.steps is not None and args.steps < 1:
        raise InputError("--steps: must be >= 1")
    import jax
    import jax.numpy as jnp
    from tqdm import tqdm

    from jaxiil.arm import baselines
    from jaxiil.arm import config as arm_config
    from jaxiil.arm.env import make_env

    cfg = arm_config.load(args.config) if args.config else arm_config.ArmEnvConfig()
    env = make_env(cfg)
    params = env.default_params
    steps = args.steps or cfg.task.episode_steps
    if args.policy == "raster":
        policy = baselines.raster_policy(cfg)
    elif args.policy == "random":
        policy = baselines.random_policy()
    else:

        def policy(key, k):
            return jnp.array([-1.0, -1.0, 0.0, 0.0])

    with tqdm(total=steps, desc="simulating", unit="step") as bar:
        rec = record(env, params, jax.random.PRNGKey(args.seed), policy, steps, progress=bar)
    path = save(rec, cfg, out, args.fps)
    print(f"wrote {path}")
    return 0

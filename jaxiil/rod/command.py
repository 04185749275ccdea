"""`jaxiil rod-sim SCENARIO.yaml --out traj.npz [--plot rod.png]`."""

from __future__ import annotations

import argparse
import sys

from jaxiil.errors import InputError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", help="rod scenario YAML (see DESIGN.md, 'Rod scenario file')")
    parser.add_argument(
        "--out",
        required=True,
        help="trajectory .npz to write (t, positions, directors, contact_forces)",
    )
    parser.add_argument("--plot", metavar="PNG", help="also draw the rod at a few times")
    parser.add_argument(
        "--plot-times",
        metavar="T",
        type=float,
        nargs="+",
        help="times (s) to draw (default: five, evenly spaced)",
    )
    parser.add_argument("--x64", action="store_true", help="simulate in float64")
    parser.add_argument(
        "--kernel",
        choices=("auto", "xla", "native"),
        default="auto",
        help="the JAX scan compiled by XLA, or the fused CPU kernel (jaxiil.rod.native); "
        "auto: native where it builds (default)",
    )


def run(args: argparse.Namespace) -> int:
    from jaxiil.rod.scenario import load_scenario

    if not args.out.endswith(".npz"):
        raise InputError(f"--out must name a .npz file, got {args.out!r}")
    if args.plot and not args.plot.endswith(".png"):
        raise InputError(f"--plot must name a .png file, got {args.plot!r}")
    import jax

    if args.x64:
        jax.config.update("jax_enable_x64", True)
    scenario = load_scenario(args.scenario)
    kernel = args.kernel
    if kernel != "xla":
        from jaxiil.rod import native

        if native.available():
            kernel = "native"
        elif kernel == "native":
            raise InputError(f"--kernel native: {native.unavailable_reason()}")
        else:
            kernel = "xla"
    traj, blown_up_at = simulate_scenario(scenario, progress=True, kernel=kernel)
    from jaxiil.atomic import save_npz

    save_npz(args.out, **traj)
    print(
        f"wrote {args.out}: {len(traj['t'])} frames over {traj['t'][-1]:.3g} s, "
        f"tip at {traj['positions'][-1, -1].round(4).tolist()} m"
    )
    if args.plot:
        plot_trajectory(traj, scenario, args.plot, args.plot_times)
        print(f"wrote {args.plot}")
    if blown_up_at is not None:
        print(
            f"jaxiil rod-sim: warning: the simulation blew up near t = {blown_up_at:.4g} s; "
            "the trajectory holds the last good state from then on",
            file=sys.stderr,
        )
        return 1
    return 0


def simulate_scenario(scenario, progress: bool = False, kernel: str = "xla"):
    """Run a scenario; returns (trajectory dict in the DESIGN.md layout, blow-up time or None).

    kernel: "xla" or "native" (`jaxiil.rod.step.simulate`)."""
    import jax
    import numpy as np
    from tqdm import tqdm

    from jaxiil.rod.scenario import build
    from jaxiil.rod.step import simulate

    scene, state = build(scenario)
    sim = scenario.sim
    chunk = max(1, min(sim.n_saves, 50))
    run_chunk = jax.jit(simulate, static_argnums=(2, 3, 4))
    frames = [state]
    forces = [np.zeros((scenario.rod.n_elem, 3))]
    done = 0
    bar = tqdm(
        total=sim.n_saves * sim.save_every,
        unit="substep",
        disable=not progress,
        desc="rod-sim",
        leave=False,
    )
    while done < sim.n_saves:
        k = min(chunk, sim.n_saves - done)
        state, saved, f = run_chunk(scene, state, k, sim.save_every, kernel)
        frames.extend(jax.tree.map(lambda a, i=i: a[i], saved) for i in range(k))
        forces.extend(np.asarray(f[i]).T for i in range(k))
        done += k
        bar.update(k * sim.save_every)
    bar.close()
    t = np.arange(len(frames)) * sim.save_every * sim.dt
    positions = np.stack([np.asarray(s.x).T for s in frames])
    directors = np.stack([np.asarray(s.Q).transpose(2, 0, 1) for s in frames])
    blown = np.array([bool(s.blown_up) for s in frames])
    blown_up_at = float(t[np.argmax(blown)]) if blown.any() else None
    traj = {
        "t": t,
        "positions": positions,
        "directors": directors,
        "contact_forces": np.stack(forces),
    }
    return traj, blown_up_at


def plot_trajectory(traj, scenario, path: str, times=None) -> None:
    """Side (x-z) and top (x-y) views of the rod at a few times, obstacles in grey."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from jaxiil.atomic import atomic_path

    t = traj["t"]
    if times is None:
        idx = np.unique(np.linspace(0, len(t) - 1, 5).round().astype(int))
    else:
        idx = np.unique([int(np.argmin(np.abs(t - ti))) for ti in times])
    fig, axes = plt.subplots(1, 2, figsize=(10, 5))
    colors = plt.cm.viridis(np.linspace(0, 1, len(idx)))
    for ax, (a, b), name in zip(axes, [(0, 2), (0, 1)], ["side (x-z)", "top (x-y)"], strict=True):
        for o in scenario.obstacles:
            if o["kind"] == "cylinder":
                _draw_cylinder(ax, o, a, b)
        for color, i in zip(colors, idx, strict=True):
            p = traj["positions"][i]
            ax.plot(p[:, a], p[:, b], "-o", ms=2, color=color, label=f"t = {t[i]:.2f} s")
            touching = np.linalg.norm(traj["contact_forces"][i], axis=1) > 0
            if touching.any():
                mid = 0.5 * (p[1:] + p[:-1])
                ax.plot(mid[touching, a], mid[touching, b], "rx", ms=5)
        ax.set_aspect("equal")
        ax.set_title(name)
        ax.set_xlabel("xyz"[a] + " (m)")
        ax.set_ylabel("xyz"[b] + " (m)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(
        f"rod-sim: n_elem = {scenario.rod.n_elem}, L = {scenario.rod.length} m "
        "(red x: elements in contact)"
    )
    fig.tight_layout()
    with atomic_path(path, ".png") as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def _draw_cylinder(ax, cylinder, a: int, b: int) -> None:
    """The cylinder's outline in the view spanned by world axes a and b (grey)."""
    import matplotlib.patches as mpatches
    import numpy as np

    c, axis = np.array(cylinder["center"]), np.array(cylinder["axis"], float)
    axis = axis / np.linalg.norm(axis)
    R, h = cylinder["radius"], cylinder["length"] / 2
    in_plane = np.array([axis[a], axis[b]])
    if np.linalg.norm(in_plane) < 1e-6:  # seen along its axis: a disc
        ax.add_patch(mpatches.Circle((c[a], c[b]), R, color="0.6", alpha=0.6))
        return
    u = in_plane / np.linalg.norm(in_plane)
    half_len = h * np.linalg.norm(in_plane)
    perp = np.array([-u[1], u[0]])
    corners = [
        np.array([c[a], c[b]]) + sa * half_len * u + sb * R * perp
        for sa, sb in [(-1, -1), (1, -1), (1, 1), (-1, 1)]
    ]
    ax.add_patch(mpatches.Polygon(corners, color="0.6", alpha=0.6))

"""Which objects the finger can lift, set against the push that topples them (session 16).

For each object of a grid of masses, radii and arm-object frictions (one value each, no
draws), the privileged grasp (`finger_oracle`, after teacher_probe.py's raster search) tries
to lift it, and the script prints its success next to the horizontal push that topples the
object when it meets it at a height h. A standing cylinder of mass m and radius r, pushed at
height h, tips about its rim once F h > m g r, whatever its height or where its centre of mass
lies. The encounter of `task.encounter_force` wants a push the IMUs show (0.3 N, session 14)
that the object survives; the lift wants an object the finger can hold. This asks where both
hold. Every object runs in one batch on one compiled step (per-env `EnvParams.ranges`, as in
grasp_plan_sweep.py), each on the same placements.

    python experiments/scripts/lift_capacity.py [--config experiments/configs/arm_stable_20s.yaml]
        [--masses 0.15 0.25] [--radii 0.025] [--frictions 0.75] [--heights 0.26 0.1]
        [--envs 128] [--seed 7] [--json]
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
CONFIG = HERE.parent / "configs" / "arm_stable_20s.yaml"
GRAVITY = 9.81  # m/s^2


def topple_force(mass: float, radius: float, height: float) -> float:
    """N: the horizontal push at `height` (m) that tips a standing cylinder about its rim."""
    return mass * GRAVITY * radius / height


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=str(CONFIG), help="the env's YAML (finger routing)")
    ap.add_argument("--masses", type=float, nargs="+", default=[0.15, 0.2, 0.25, 0.3])
    ap.add_argument("--radii", type=float, nargs="+", default=[0.025])
    ap.add_argument("--frictions", type=float, nargs="+", default=[0.75])
    ap.add_argument("--heights", type=float, nargs="+", default=[0.26, 0.1], help="push heights, m")
    ap.add_argument("--envs", type=int, default=128)
    ap.add_argument("--approach", type=int, default=12, help="guide.approach_steps")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--json", action="store_true", help="print JSON instead of a table")
    args = ap.parse_args()
    for name in ("masses", "radii", "heights"):
        bad = [v for v in getattr(args, name) if not v > 0.0]
        if bad:
            ap.error(f"--{name}: every value must be > 0, got {bad}")
    if any(not v >= 0.0 for v in args.frictions):
        ap.error(f"--frictions: every value must be >= 0, got {args.frictions}")

    sys.path.insert(0, str(HERE))  # teacher_probe.py and grasp_plan_sweep.py, beside this file
    import numpy as np
    from grasp_plan_sweep import object_params
    from teacher_probe import probe

    from jaxiil.arm.register import blind_grasp

    # Every object in one batch on one compiled step: per-env EnvParams.ranges fixed at the
    # cell's values, each cell on the same placements (teacher_probe.probe's `cells`).
    env = blind_grasp(config=args.config)
    objects = [
        {"mass": m, "radius": r, "friction": f}
        for m, r, f in itertools.product(args.masses, args.radii, args.frictions)
    ]
    per_env = lambda key: np.repeat([o[key] for o in objects], args.envs)  # noqa: E731
    params = object_params(env, per_env("radius"), per_env("mass"), per_env("friction"))
    probed = probe(
        env, "oracle", args.envs, args.approach, args.seed, params=params, cells=len(objects)
    )
    rows = [
        {
            **obj,
            "topple_force": {
                f"{h:g}": topple_force(obj["mass"], obj["radius"], h) for h in args.heights
            },
            "episodes": r["episodes"],
            "success": r["success"],
            "early_contacts": r["early_contacts"],
            "success_given_early": r["success_given_early"],
        }
        for obj, r in zip(objects, probed, strict=True)
    ]
    if args.json:
        print(json.dumps({"config": args.config, "rows": rows}, indent=2))
        return
    heads = " | ".join(f"topples at {h:g} m (N)" for h in args.heights)
    print(f"| mass (kg) | radius (m) | friction | {heads} | lifted | lifted, early contacts |")
    print("| --- | --- | --- | " + "--- | " * len(args.heights) + "--- | --- |")
    for r in rows:
        forces = " | ".join(f"{f:.2f}" for f in r["topple_force"].values())
        print(
            f"| {r['mass']:g} | {r['radius']:g} | {r['friction']:g} | {forces} "
            f"| {r['success']:.3f} | {r['success_given_early']:.3f} ({r['early_contacts']}) |"
        )


if __name__ == "__main__":
    main()

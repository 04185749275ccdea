"""Does a fine-tuned policy still grasp in the simulator it was trained in? (docs/adaptation.md)

In the reality model a policy that grasps rarely there (2 of 288 behind the mapper) cannot show
whether fine-tuning kept or lost its grasp; in the nominal simulation the source policy lifts
17 of 288. This measures the fine-tuned actor of each `jaxiil gap adapt` output in the nominal
simulation of its source run, with the placements `gap adapt`'s rows use (its `--seed`'s
evaluation key), so that each line compares with the adapt.md row "simulation-trained,
nominal simulation".

    python experiments/scripts/finetuned_in_sim.py OUT [OUT ...] [--episodes 288] [--seed 0]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("outs", nargs="+", metavar="OUT", help="`jaxiil gap adapt` outputs")
    parser.add_argument("--episodes", type=int, default=288, help="episodes per policy")
    parser.add_argument("--seed", type=int, default=0, help="gap adapt's --seed")
    args = parser.parse_args()

    import jax

    from jaxiil.agents.checkpoint import restore_actor
    from jaxiil.agents.envs import make_env
    from jaxiil.reality import adapt_measure, finetune

    # gap adapt's evaluation key: the third of its seed's key split in three
    _, _, k_eval = jax.random.split(jax.random.key(args.seed), 3)
    for out in map(Path, args.outs):
        source = json.loads((out / "source.json").read_text())
        cfg = finetune.load_run_config(source["run"])
        env = make_env(cfg.env.name, cfg.env.kwargs)
        actor, _ = restore_actor(out / finetune.FINETUNE_STAGE_DIR / "checkpoints")
        m = adapt_measure.measure(cfg, source["stage"], env, actor, k_eval, args.episodes)
        anchor = json.loads((out / "config.json").read_text()).get("finetune", {})
        print(
            f"{out} (anchor {anchor.get('anchor_weight', 0.0):g}, "
            f"{anchor.get('anchor_phases', 'grasp')}): nominal simulation success "
            f"{100 * m['success']:.1f} % ({100 * m['success_lo']:.1f} - "
            f"{100 * m['success_hi']:.1f} %), encounter {100 * m['encounter']:.1f} %, "
            f"coverage {m['coverage']:.3f}, return {m['return']:.2f}",
            flush=True,
        )


if __name__ == "__main__":
    main()

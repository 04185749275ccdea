"""`jaxiil gap adapt`: the paper's two-stage sim-to-real adaptation, run and measured.

    jaxiil gap adapt --run DIR --out OUT [--effects NAME=VALUE,... | --effects-file FX.yaml]
                     [--seed S] [--pairs N] [--mapper-gru 64] [--mapper-steps N]
                     [--finetune-iters N] [--eval-envs N]
                     [--anchor-weight W] [--anchor-phases grasp|all]
                     [--effect-run DIR | --effect-config CFG.yaml | --diagnosis REPORT.json
                      | --no-effect-run] [--resume]

From a trained run and the effects a real arm shows (the reality model, `jaxiil.reality.model`;
by default `REAL_ARM_EFFECTS`, every effect at a magnitude inside its plausible range):

1. paired data: N trials in the reality model (half driven by the policy, half by smooth random
   commands) and the same actions replayed in the nominal simulator from the same initial
   states (`adapt_pairs`) -> OUT/pairs.npz;
2. the observation mapper trained on them, its held-out error reported (`mapper`)
   -> OUT/mapper.npz;
3. the run's policy fine-tuned in the reality model behind the frozen mapper (`finetune`)
   -> OUT/finetune/, OUT/config.json (`jaxiil export --run OUT` then writes policy + mapper);
   with `--anchor-weight W` > 0 the fine-tuning is anchored to the simulation policy's own
   deterministic actions after the first contact (`finetune` config section; 0, the default,
   is the paper's plain fine-tuning);
4. beside them, a policy trained with the effects in its training simulator: `--effect-run`
   (an existing run), or trained here into OUT/effect_run with `--effect-config`, or with the
   run's own config and as its env the simulator plus the effects a diagnosis selected
   (`--diagnosis`: the `selected` effects of a `jaxiil gap diagnose` report.json, at their
   fitted values), or by default the reality model's own (planted) effects;
5. every policy measured on the reality model, the same placements for all (`adapt_measure`)
   -> OUT/adapt.json and OUT/adapt.md (the table, with the paper's 91.4 % / 71.1 %).
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import time
from pathlib import Path
from typing import Any

from jaxiil.errors import InputError

REAL_ARM_EFFECTS = (
    "imu_misalignment=5,imu_filter=1,sensor_latency=100,tendon_friction=0.15,tendon_slack=2,"
    "actuator_latency=50,base_lag=0.3,stiffness=0.2,damping=0.5,precurvature=0.5,imu_mass=4"
)


def _positive(name: str):
    def check(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be an integer, got {text!r}") from None
        if value < 1:
            raise argparse.ArgumentTypeError(f"{name} must be >= 1, got {value}")
        return value

    return check


def _float_at_least(name: str, low: float, strict: bool):
    """An argparse type: a finite number >= low (> low if strict)."""

    def check(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name}: not a number: {text!r}") from None
        if not (math.isfinite(value) and (value > low if strict else value >= low)):
            bound = f"> {low:g}" if strict else f">= {low:g}"
            raise argparse.ArgumentTypeError(f"{name} must be finite and {bound}, got {text}")
        return value

    return check


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = (__doc__ or "").split("\n\n")[0]
    parser.add_argument("--run", required=True, metavar="DIR", help="a `jaxiil train` run")
    parser.add_argument("--out", required=True, metavar="OUT", help="output directory")
    fx = parser.add_mutually_exclusive_group()
    fx.add_argument(
        "--effects",
        default=None,
        metavar="NAME=VALUE,...",
        help=f"the reality model's effects (default: {REAL_ARM_EFFECTS})",
    )
    fx.add_argument("--effects-file", default=None, metavar="FX.yaml", help="effects, YAML form")
    parser.add_argument("--seed", type=int, default=0, help="effects' and data's seed")
    parser.add_argument(
        "--stage", choices=("iil", "exploration"), default=None, help="the run's stage to adapt"
    )
    parser.add_argument(
        "--pairs", type=_positive("--pairs"), default=64, help="paired trials (default 64)"
    )
    parser.add_argument(
        "--mapper-gru",
        default="32",
        metavar="H[,H...]",
        help="mapper GRU layer sizes (default 32)",
    )
    parser.add_argument(
        "--mapper-steps", type=_positive("--mapper-steps"), default=1500, help="mapper updates"
    )
    parser.add_argument(
        "--finetune-iters",
        type=_positive("--finetune-iters"),
        default=30,
        help="fine-tuning iterations, warm-up included (default 30)",
    )
    parser.add_argument(
        "--finetune-envs", type=_positive("--finetune-envs"), default=None, help="default: run's"
    )
    parser.add_argument(
        "--eval-envs", type=_positive("--eval-envs"), default=64, help="episodes per condition"
    )
    parser.add_argument(
        "--anchor-weight",
        type=_float_at_least("--anchor-weight", 0.0, strict=False),
        default=0.0,
        metavar="W",
        help="weight of the anchor that pulls the fine-tuned actor's deterministic action "
        "towards the simulation policy's (config finetune.anchor_weight; default 0: none)",
    )
    parser.add_argument(
        "--anchor-phases",
        choices=("grasp", "all"),
        default="grasp",
        help="where the anchor applies: after the first contact (grasp, default) or everywhere",
    )
    parser.add_argument(
        "--reality-dt",
        type=_float_at_least("--reality-dt", 0.0, strict=True),
        default=None,
        metavar="SECONDS",
        help="the reality model's integration step (default: the run's task.dt). Channel "
        "friction's pre-sliding is stiff: with tendon_friction, 5e-5 keeps the graspable arm "
        "from blowing up (docs/arm.md)",
    )
    parser.add_argument(
        "--reality-stall",
        type=_float_at_least("--reality-stall", 0.0, strict=True),
        default=None,
        metavar="N",
        help="the real servos' stall tension (tendons.stall_tension of the reality model's arm; "
        "default: the run's). Without one, friction's higher servo-end tension pulls the "
        "graspable arm beyond ~150 N, where it blows up at any step (docs/arm.md)",
    )
    eff = parser.add_mutually_exclusive_group()
    eff.add_argument("--effect-run", default=None, metavar="DIR", help="a run trained with them")
    eff.add_argument(
        "--effect-config", default=None, metavar="CFG.yaml", help="train one with this config"
    )
    eff.add_argument(
        "--diagnosis",
        default=None,
        metavar="REPORT.json",
        help="train it with the effects a `jaxiil gap diagnose` report selected, at their "
        "fitted values (instead of the reality model's own)",
    )
    eff.add_argument("--no-effect-run", action="store_true", help="skip that comparison")
    parser.add_argument("--resume", action="store_true", help="reuse what OUT already holds")
    parser.add_argument("--no-progress", action="store_true", help="no progress output")


def _gru_sizes(text: str) -> tuple[int, ...]:
    try:
        sizes = tuple(int(s) for s in text.split(",") if s.strip())
    except ValueError:
        raise InputError(f"--mapper-gru: expected sizes like 64 or 64,64, got {text!r}") from None
    if not sizes or any(h < 1 for h in sizes):
        raise InputError(f"--mapper-gru: sizes must be >= 1, got {text!r}")
    return sizes


def _effects_section(args: argparse.Namespace) -> tuple[Any, Any]:
    """(the env section's `effects` value, the EffectSet), both checked."""
    from jaxiil.reality.adapt_env import effect_set

    if args.effects_file:
        import yaml

        from jaxiil.yamlio import Loader

        path = Path(args.effects_file)
        if not path.is_file():
            raise InputError(f"--effects-file: {path} does not exist")
        try:
            data = yaml.load(path.read_text(), Loader=Loader)
        except yaml.YAMLError as err:
            raise InputError(f"--effects-file {path}: not valid YAML: {err}") from None
        if not isinstance(data, dict) or "effects" not in data:
            raise InputError(f"--effects-file {path}: expected a mapping with an `effects:` key")
        section: Any = {"effects": data["effects"]}
    else:
        section = REAL_ARM_EFFECTS if args.effects is None else args.effects
    return section, effect_set(section, args.seed)


def _check_args(args: argparse.Namespace) -> None:
    run = Path(args.run)
    if not run.is_dir():
        raise InputError(f"--run: run directory {run} does not exist")
    if not (run / "config.json").is_file():
        raise InputError(f"--run: {run} has no config.json (not a `jaxiil train` run)")
    out = Path(args.out)
    if out.resolve() == run.resolve():
        raise InputError("--out must differ from --run (the run is read, never written)")
    if out.exists() and any(out.iterdir()) and not args.resume:
        raise InputError(f"--out: {out} is not empty: pass --resume to continue, or another --out")
    if args.effect_run and not (Path(args.effect_run) / "config.json").is_file():
        raise InputError(f"--effect-run: {args.effect_run} is not a `jaxiil train` run")
    if args.effect_config and not Path(args.effect_config).is_file():
        raise InputError(f"--effect-config: {args.effect_config} does not exist")
    if args.diagnosis:
        diagnosed_effects(args.diagnosis)


def diagnosed_effects(path: str | Path) -> str:
    """The effects a `jaxiil gap diagnose` report selected, as "NAME=VALUE,..." (CLI units).

    Raises:
      InputError: a missing or malformed report, or one that selected no effect.
    """
    import json

    from jaxiil.reality.effects import parse_effects

    path = Path(path)
    if not path.is_file():
        raise InputError(f"--diagnosis: {path} does not exist")
    try:
        report = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise InputError(f"--diagnosis {path}: not a JSON report ({err})") from None
    chosen = (report.get("selected") or {}).get("effects") if isinstance(report, dict) else None
    if not isinstance(chosen, list):
        raise InputError(f"--diagnosis {path}: no `selected.effects` list (not a diagnose report)")
    if not chosen:
        raise InputError(
            f"--diagnosis {path}: the diagnosis selected no effect (the nominal simulator "
            "already explains the logs): nothing to add to the training simulator"
        )
    parts = []
    for i, item in enumerate(chosen):
        if not isinstance(item, dict) or "effect" not in item or "fitted" not in item:
            raise InputError(f"--diagnosis {path}: selected.effects[{i}] lacks effect/fitted")
        value = item["fitted"]
        if not isinstance(value, int | float) or not math.isfinite(value):
            raise InputError(f"--diagnosis {path}: selected.effects[{i}].fitted = {value!r}")
        parts.append(f"{item['effect']}={float(value):.6g}")
    text = ",".join(parts)
    try:
        parse_effects(text)  # names and ranges checked here, not after a training run
    except InputError as err:
        raise InputError(f"--diagnosis {path}: {err}") from None
    return text


def _say(args: argparse.Namespace, text: str) -> None:
    if not args.no_progress:
        print(f"[adapt {time.strftime('%H:%M:%S')}] {text}", flush=True)


def _fmt_rate(v: float) -> str:
    return "n/a" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{100 * v:.1f} %"


def _finetune_line(ft: dict[str, Any]) -> str:
    """The fine-tuning's length and anchor in words (a report from before anchors: none)."""
    weight = ft.get("anchor_weight") or 0.0
    anchor = (
        f"anchored to the simulation policy's actions (weight {weight:g}, "
        f"{'after the first contact' if ft.get('anchor_phases') == 'grasp' else 'every step'})"
        if weight > 0
        else "no anchor"
    )
    return f"Fine-tuning: {ft.get('iterations', 'n/a')} iterations, {anchor}."


def _stall(tension: float | None) -> str:
    if tension is None:
        return "n/a"
    return f"{tension:g} N" if tension > 0 else "none"


def _markdown(report: dict[str, Any]) -> str:
    rows = report["conditions"]
    lines = [
        "# Sim-to-real adaptation on the reality model",
        "",
        f"Run: `{report['run']}` (stage {report['stage']}, step {report['step']}); effects: "
        f"{report['effects']['described']} (seed {report['effects']['seed']}); the reality "
        f"model integrated at dt = {report.get('reality_dt', float('nan')):.3g} s, servo stall "
        f"tension {_stall(report.get('reality_stall_tension'))}.",
        f"Each row: {report['eval']['episodes_per_condition']} deterministic episodes, the same "
        "object placements for every row. Success with its 95 % Wilson interval.",
        _finetune_line(report.get("finetune") or {}),
        "",
        "| policy | measured in | observations | success | 95 % CI | encounter | coverage "
        "| return | episodes |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for row in rows:
        m = row.get("metrics")
        if m is None:
            lines.append(
                f"| {row['policy']} | {row['env']} | {row['observations']} | "
                f"not measured: {row['note']} | | | | | |"
            )
            continue
        ci = f"{_fmt_rate(m['success_lo'])} – {_fmt_rate(m['success_hi'])}"
        lines.append(
            f"| {row['policy']} | {row['env']} | {row['observations']} | "
            f"{_fmt_rate(m['success'])} | {ci} | {_fmt_rate(m['encounter'])} | "
            f"{m['coverage']:.3f} | {m['return']:.2f} | {int(m['episodes'])} |"
        )
    lines += [
        f"| paper (reference) | simulation | exact frames | {_fmt_rate(0.914)} | | | | | |",
        f"| paper (reference) | real arm | mapped IMU | {_fmt_rate(0.711)} | | | | | |",
        "",
        "## The mapper",
        "",
    ]
    mrep = report["mapper"]
    held, raw = mrep["heldout"], mrep["heldout_unmapped"]
    lines += [
        f"Trained on {mrep['trials']['train']} paired trials "
        f"({mrep['trials'].get('validation', 0)} more for early stopping; kept the parameters "
        f"after update {mrep.get('kept_step', 'n/a')}), held out {mrep['trials']['heldout']} "
        f"({mrep['steps_per_trial']} observations each; {report['pairs']['dropped']} trials "
        "dropped for a blow-up).",
        "",
        "| held-out error vs the nominal simulation | mean geodesic (deg) | per sensor (deg) "
        "| MSE |",
        "| --- | --- | --- | --- |",
        f"| raw reality-model observations | {raw['geodesic_deg']:.2f} | "
        f"{', '.join(f'{v:.2f}' for v in raw['geodesic_deg_per_sensor'])} | {raw['mse']:.3g} |",
        f"| mapped (projected to rotations) | {held['geodesic_deg']:.2f} | "
        f"{', '.join(f'{v:.2f}' for v in held['geodesic_deg_per_sensor'])} | {held['mse']:.3g} |",
        "",
        "## How it was run",
        "",
        f"`{report['command']}`",
        "",
        f"Device: {report['device']}; wall time {report['wall_s']:.0f} s "
        f"({', '.join(f'{k} {v:.0f} s' for k, v in report['timings_s'].items())})"
        + (
            f"; reused from an earlier invocation (not timed here): {', '.join(report['reused'])}"
            if report.get("reused")
            else ""
        )
        + ".",
        "",
    ]
    return "\n".join(lines)


def _real_arm_section(
    base: dict[str, Any], dt: float | None, stall: float | None
) -> dict[str, Any]:
    """The run's env section with the reality model's own step and servo limit (section
    overrides of the arm env, see jaxiil/arm/register.py); the run's where None."""
    out = dict(base)
    if dt is not None:
        out["task"] = dict(out.get("task") or {}, dt=dt)
    if stall is not None:
        out["tendons"] = dict(out.get("tendons") or {}, stall_tension=stall)
    return out


def run(args: argparse.Namespace) -> int:
    _check_args(args)
    gru = _gru_sizes(args.mapper_gru)
    fx_section, fx = _effects_section(args)

    import jax
    import numpy as np

    from jaxiil.agents import checkpoint, program
    from jaxiil.agents.checkpoint import restore_actor
    from jaxiil.agents.config import config_to_dict, replace
    from jaxiil.agents.envs import make_env
    from jaxiil.agents.networks import Networks
    from jaxiil.atomic import save_npz
    from jaxiil.reality import adapt_measure, finetune, mapper
    from jaxiil.reality.adapt_env import reality_env
    from jaxiil.reality.adapt_pairs import collect_pairs

    t_start = time.perf_counter()
    timings: dict[str, float] = {}
    reused: list[str] = []  # steps done by an earlier invocation (--resume): not in the timings
    run_dir, out = Path(args.run), Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    src_cfg, stage, learner, _, step = finetune.restore_learner(run_dir, args.stage)
    base_section = config_to_dict(src_cfg.env)
    if base_section.get("name") not in ("blind_grasp", "soft_arm"):
        raise InputError(f"--run: {run_dir} was trained on env {base_section.get('name')!r}; "
                         "the reality model wraps the blind-grasp arm env")  # fmt: skip
    sim_env = make_env(src_cfg.env.name, src_cfg.env.kwargs)
    # the reality model's arm: the run's, with its own step and servo limit where given; the
    # mapped env of fine-tuning and measurement wraps this same arm (a training simulator, the
    # effect run's, keeps the run's own)
    real_base = _real_arm_section(base_section, args.reality_dt, args.reality_stall)
    real = reality_env(real_base, fx_section, args.seed)
    nets = Networks(sim_env.observation_size, sim_env.action_size, src_cfg.network)
    key = jax.random.key(args.seed)
    k_pairs, k_fit, k_eval = jax.random.split(key, 3)

    # 1. paired trials -----------------------------------------------------------------------
    pairs_path = out / "pairs.npz"
    t = time.perf_counter()
    if args.resume and pairs_path.is_file():
        with np.load(pairs_path) as data:
            pairs = {k: data[k] for k in data.files}
        pairs["dropped"] = int(pairs["dropped"])
        reused.append("pairs")
        _say(args, f"reusing {pairs_path}")
    else:
        n_steps = adapt_measure.episode_steps(sim_env)
        _say(args, f"collecting {args.pairs} paired trials of {n_steps} steps ({fx.describe()})")
        pairs = collect_pairs(
            real, sim_env, nets, learner.actor_params, args.pairs, n_steps, k_pairs
        )
        save_npz(str(pairs_path), **pairs)
    timings["pairs"] = time.perf_counter() - t
    if len(pairs["real"]) < 2:
        raise InputError(f"only {len(pairs['real'])} paired trials survived: use more --pairs")

    # 2. the mapper --------------------------------------------------------------------------
    mapper_path = out / "mapper.npz"
    t = time.perf_counter()
    if args.resume and mapper_path.is_file():
        spec, mparams, header = mapper.load_mapper(mapper_path)
        mreport = header["report"]
        reused.append("mapper")
        _say(args, f"reusing {mapper_path}")
    else:
        spec = mapper.MapperSpec(sim_env.observation_size, gru)
        _say(args, f"training the mapper (GRU {list(gru)}, {args.mapper_steps} updates)")
        mparams, mreport = mapper.fit(
            spec,
            pairs["real"],
            pairs["sim"],
            k_fit,
            # few trials: early stopping on a fifth of the training trials, and weight decay
            mapper.FitConfig(steps=args.mapper_steps, validation_fraction=0.2, weight_decay=1e-2),
            progress=not args.no_progress,
        )
        mapper.save_mapper(mapper_path, spec, mparams, mreport)
    timings["mapper"] = time.perf_counter() - t
    _say(
        args,
        f"mapper held-out error {mreport['heldout']['geodesic_deg']:.2f} deg "
        f"(unmapped {mreport['heldout_unmapped']['geodesic_deg']:.2f} deg)",
    )

    # 3. fine-tuning behind the frozen mapper -------------------------------------------------
    mapped_section = {
        "name": "reality",
        "base": real_base,
        "effects": fx_section,
        "seed": args.seed,
        "mapper": str(mapper_path.resolve()),
    }
    t = time.perf_counter()
    loop = {"iters": args.finetune_iters, "warmup_iters": 1, "eval_every": 0}
    if args.finetune_envs:
        loop["num_envs"] = args.finetune_envs
    ft_was_done = (out / finetune.FINETUNE_STAGE_DIR / "complete.json").is_file()
    _say(args, f"fine-tuning {args.finetune_iters} iterations in the mapped reality model")
    anchor = {"anchor_weight": args.anchor_weight, "anchor_phases": args.anchor_phases}
    ft = finetune.finetune(
        run_dir,
        out,
        mapped_section,
        loop,
        stage=stage,
        resume=args.resume,
        progress=not args.no_progress,
        anchor=anchor,
    )
    timings["finetune"] = time.perf_counter() - t
    if args.resume and ft_was_done:
        reused.append("finetune")
    ft_actor = ft["state"].learner.actor_params
    mapped_env = make_env("reality", {k: v for k, v in mapped_section.items() if k != "name"})

    # 4. a policy trained with the effects in its simulator -----------------------------------
    t = time.perf_counter()
    effect: dict[str, Any] = {}
    if args.effect_run:
        e_dir = Path(args.effect_run)
        e_cfg = finetune.load_run_config(e_dir)
        effect = {"run": str(e_dir), "trained_here": False, "env": config_to_dict(e_cfg.env)}
    elif not args.no_effect_run:
        from jaxiil.agents.config import load_config

        e_dir = out / "effect_run"
        if args.effect_config:
            e_cfg = load_config(args.effect_config)
        elif args.diagnosis:
            e_cfg = replace(
                src_cfg,
                env={"name": "reality", "base": base_section,
                     "effects": diagnosed_effects(args.diagnosis), "seed": args.seed},
            )  # fmt: skip
        else:
            e_cfg = replace(
                src_cfg,
                env={"name": "reality", "base": base_section, "effects": fx_section,
                     "seed": args.seed},
            )  # fmt: skip
        _say(args, f"training a policy with the effects in its simulator into {e_dir}")
        program.train(e_cfg, e_dir, resume=e_dir.exists(), progress=not args.no_progress)
        effect = {
            "run": str(e_dir),
            "trained_here": True,
            "env": config_to_dict(e_cfg.env),
            "diagnosis": args.diagnosis,
        }
    timings["effect_run"] = time.perf_counter() - t

    # 5. measurement on the reality model -----------------------------------------------------
    t = time.perf_counter()
    src_actor = learner.actor_params
    n = args.eval_envs
    rows: list[dict[str, Any]] = []

    def row(policy, env_name, observations, cfg, env, actor, stage_):
        _say(args, f"measuring: {policy} in {env_name} ({observations})")
        m = adapt_measure.measure(cfg, stage_, env, actor, k_eval, n)
        rows.append({"policy": policy, "env": env_name, "observations": observations, "metrics": m})

    row("simulation-trained", "nominal simulation", "exact frames", src_cfg, sim_env, src_actor,
        stage)  # fmt: skip
    row("simulation-trained, as is", "reality model", "raw IMU", src_cfg, real, src_actor, stage)
    row("simulation-trained + mapper", "reality model", "mapped", src_cfg, mapped_env, src_actor,
        stage)  # fmt: skip
    row("mapper + fine-tuned", "reality model", "mapped", ft["config"], mapped_env, ft_actor,
        stage)  # fmt: skip
    if effect:
        e_stage = finetune.pick_stage(e_dir)
        e_actor, e_step = restore_actor(e_dir / e_stage / "checkpoints")
        e_effects = config_to_dict(e_cfg.env).get("effects")
        same = e_effects == fx_section
        if args.diagnosis:
            note = f" (the diagnosed: {e_effects})"
        else:
            note = "" if same else " (its own effects)"
        if not (e_dir / e_stage / "complete.json").is_file() or e_stage != "iil":
            note += f" (unfinished: {e_stage} stage at iteration {e_step})"
        effect.update(stage=e_stage, step=e_step)
        row(f"trained with the effects in simulation{note}", "reality model", "raw IMU", e_cfg,
            real, e_actor, e_stage)  # fmt: skip
    else:
        rows.append({"policy": "trained with the effects in simulation", "env": "reality model",
                     "observations": "raw IMU", "metrics": None,
                     "note": "--no-effect-run"})  # fmt: skip
    timings["measure"] = time.perf_counter() - t

    dev = jax.devices()[0]
    report = {
        "run": str(run_dir),
        "stage": stage,
        "step": step,
        "effects": {"spec": fx_section, "described": fx.describe(), **fx.to_meta()},
        "reality_dt": float(real.arm_env.dt),
        "reality_stall_tension": float(real.arm_env.config.tendons.stall_tension),
        "pairs": {
            "trials": int(len(pairs["real"])),
            "dropped": int(pairs["dropped"]),
            "policy_driven": int(np.sum(pairs["policy"])),
            "steps": int(pairs["real"].shape[1]),
        },
        "mapper": mreport,
        "mapper_spec": spec.header(),
        "finetune": {
            "iterations": ft["iterations"],
            "num_envs": ft["config"].loop.num_envs,
            "updates": int(ft["state"].learner.updates) - int(learner.updates),
            "env_steps": int(ft["state"].env_steps),
            "source": ft["source"],
            **config_to_dict(ft["config"].finetune),  # anchor_weight, anchor_phases
        },
        "effect_run": effect or None,
        "eval": {"episodes_per_condition": n, "deterministic": True},
        "conditions": rows,
        "paper": adapt_measure.PAPER,
        "command": _command_line(),
        "device": f"{dev.platform} {getattr(dev, 'device_kind', '')}, {os.cpu_count()} cores "
        f"visible, {platform.node()}",
        "timings_s": timings,
        "reused": reused,
        "wall_s": time.perf_counter() - t_start,
    }
    checkpoint.write_json_atomic(out / "adapt.json", _jsonable(report))
    from jaxiil.atomic import atomic_open

    with atomic_open(out / "adapt.md", "w") as f:
        f.write(_markdown(report))
    _say(args, f"wrote {out / 'adapt.json'} and {out / 'adapt.md'}")
    print(_markdown(report))
    return 0


def _command_line() -> str:
    """This invocation as `jaxiil gap adapt ...` (also when run as a module)."""
    import shlex
    import sys

    argv = sys.argv[1:]
    if "adapt" in argv:
        argv = argv[argv.index("adapt") + 1 :]
    return "jaxiil gap adapt " + " ".join(shlex.quote(a) for a in argv)


def _jsonable(obj: Any) -> Any:
    """NaN -> None (strict JSON), tuples -> lists, numpy scalars -> floats."""
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, float):
        return None if math.isnan(obj) else obj
    if hasattr(obj, "item") and callable(obj.item):
        return _jsonable(obj.item())
    return obj


def main(argv: list[str] | None = None) -> int:
    """`python -m jaxiil.reality.adapt_command ...`: the same as `jaxiil gap adapt ...`."""
    import sys

    parser = argparse.ArgumentParser(prog="jaxiil gap adapt")
    add_arguments(parser)
    args = parser.parse_args(argv)
    try:
        return run(args)
    except InputError as err:
        print(f"jaxiil gap adapt: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())

"""Can a fresh actor of the run's architecture learn, offline, what the iil stage asks of it?

In the iil stage of every run so far the actor's two imitation terms stayed high over the
whole run: Eq. 2 against the frozen reference (the same architecture along the same inputs)
at 0.3-0.4 a transition, the grasp guide's teacher at 0.08-0.12 (docs/results.md, session
14). This probe separates "cannot be fitted" from "is not fitted online":

1. roll the run's frozen exploration reference out deterministically in fresh envs of the
   run's config (its own distribution), recording the network inputs, its actions, the
   largest element contact force (a step's mean) and, after each episode's encounter, the
   grasp guide's teacher's actions on the same states;
2. replay the reference from a zero state along the recorded inputs (must give its own
   actions back: a check of the probe);
3. train a fresh actor by supervised regression (whole episodes from the zero state, Adam)
   on four fifths of the episodes, reporting the held-out error as it trains. `--target`:
   - `reference`: the reference's actions everywhere (a network of its own kind can learn
     them: the bound on Eq. 2 alone);
   - `teacher`: the reference's actions before the first contact and the teacher's after
     it, what Eq. 2 and the guide's imitation ask together;
   - `phase`: -1 before the first contact and +1 from it on (`--phase-threshold F`: from
     the first step over F N instead), read off the sign: whether the observation history
     tells the phase at all.
   The IIP of the run's iil stage (when present) is scored on the same held-out episodes.

    python experiments/scripts/distill_probe.py --run RUN [--target phase] [--envs 320]
        [--updates 3000] [--json]
"""

from __future__ import annotations

import argparse
import json
from functools import partial
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxiil.agents import distributions
from jaxiil.agents.checkpoint import restore_actor
from jaxiil.agents.config import GuideConfig
from jaxiil.agents.envs import make_env
from jaxiil.agents.guide import make_guide
from jaxiil.agents.networks import Networks, unroll


def collect(cfg, reference, n_envs: int, seed: int, env_config: str | None = None):
    """The nets; inputs (T, N, input_dim); reference and teacher actions (T, N, act_dim); the
    teacher's active mask and the largest element contact force, a step's mean, N (T, N).
    `env_config`: an arm config file in place of the run's (the same search on other objects)."""
    kwargs = cfg.env.kwargs if env_config is None else {**cfg.env.kwargs, "config": env_config}
    env = make_env(cfg.env.name, kwargs)
    params = env.default_params
    guide_cfg = cfg.guide if cfg.guide.policy != "none" else GuideConfig(policy="finger_oracle")
    guide = make_guide(guide_cfg, env, n_envs)
    nets = Networks(int(env.observation_size), int(env.action_size), cfg.network)
    keys = jax.random.split(jax.random.PRNGKey(seed), n_envs)
    obs, state = jax.vmap(env.reset, in_axes=(0, None))(keys, params)
    carry = nets.zero_state((n_envs,)).actor
    memory = guide.initial_memory(n_envs)
    prev = jnp.zeros((n_envs, nets.act_dim))

    @jax.jit
    def step(carry, obs, state, memory, prev):
        x = nets.policy_input(obs, prev)
        carry, (mean, _) = nets.actor_step(reference, carry, x)
        action = distributions.mode(mean)
        g = guide.apply(state, action, memory, prev, jnp.zeros((n_envs,), bool))
        obs, state, _, _, _, info = env.step_batch(keys, state, action, params, kernel="auto")
        force = jnp.max(info["contact_force"].reshape(n_envs, -1), axis=-1)
        return carry, obs, state, g.memory, action, x, g.teacher_action, g.teacher_active, force

    out = []
    for _ in range(env.config.task.episode_steps):  # one episode: the envs end together
        carry, obs, state, memory, prev, x, teach, active, force = step(
            carry, obs, state, memory, prev
        )
        out.append(tuple(np.asarray(v) for v in (x, prev, teach, active, force)))
    xs, ref, teach, active, force = (np.stack(v) for v in zip(*out, strict=True))
    return nets, xs, ref, teach, active, force


def actions_along(nets: Networks, params, xs: jax.Array) -> jax.Array:
    """Deterministic actions (T, N, act_dim) of an actor from the zero state along inputs."""
    carry = nets.zero_state((xs.shape[1],)).actor
    resets = jnp.zeros(xs.shape[:2], bool)
    _, _, (mean, _) = unroll(partial(nets.actor_step, params), carry, xs, resets)
    return distributions.mode(mean)


def errors(pred, ref, teach, active) -> dict:
    """Mean squared action error per action component against both targets."""
    sq_ref = np.mean(np.square(pred - ref), axis=-1)
    sq_teach = np.mean(np.square(pred - teach), axis=-1)
    phase0 = ~np.cumsum(active, axis=0).astype(bool)
    return {
        "reference_all": float(sq_ref.mean()),
        "reference_before_contact": float(sq_ref[phase0].mean()) if phase0.any() else None,
        "teacher_after_contact": float(sq_teach[active].mean()) if active.any() else None,
    }


def phase_from(active: np.ndarray, force: np.ndarray, threshold: float | None) -> np.ndarray:
    """(T, N) bool, true from an episode's first contact on: the env's own phase (its teacher's
    active mask) when `threshold` is None, else from the first step whose largest contact force
    exceeds `threshold` N."""
    first = active if threshold is None else force > threshold
    return np.cumsum(first, axis=0).astype(bool)


def phase_reading(said: np.ndarray, true: np.ndarray) -> dict:
    """How well a read phase `said` (T, N) bool matches the true phase `true` (T, N) bool, in
    all, on each side of the first contact, and by control steps since it (1 at it)."""
    since = np.cumsum(true, axis=0)
    return {
        "phase_accuracy": float((said == true).mean()),
        "accuracy_before_contact": float((~said[~true]).mean()) if (~true).any() else None,
        "accuracy_after_contact": float(said[true].mean()) if true.any() else None,
        "share_after_contact": float(true.mean()),
        "accuracy_by_steps_after_contact": {
            d: float(said[since == d].mean())
            for d in (1, 2, 3, 5, 8, 12, 20, 40)
            if (since == d).any()
        },
    }


def clock_reading(true: np.ndarray) -> dict:
    """The best a reader of the clock alone does: `phase_reading` of "after the contact from
    step t* on" at the t* that reads `true` (T, N) best. A phase probe must beat it to show
    that the observations, not the elapsed time, tell the phase."""
    steps = np.arange(true.shape[0])[:, None]
    best = max(range(true.shape[0] + 1), key=lambda t: float(((steps >= t) == true).mean()))
    return {"from_step": best, **phase_reading(np.broadcast_to(steps >= best, true.shape), true)}


def force_after_contact(force: np.ndarray, active: np.ndarray) -> dict:
    """Median and 90th percentile of the largest element contact force (N) by control steps
    since the episode's first contact (1 at it): what a first touch is."""
    since = np.cumsum(np.cumsum(active, axis=0).astype(bool), axis=0)
    return {
        d: {
            "median_N": float(np.median(force[since == d])),
            "p90_N": float(np.percentile(force[since == d], 90)),
        }
        for d in (1, 2, 3, 5, 8, 12, 20)
        if (since == d).any()
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", required=True, type=Path, help="a jaxiil train run directory")
    ap.add_argument("--envs", type=int, default=320, help="episodes rolled out (a fifth held out)")
    ap.add_argument(
        "--updates", type=int, default=3000, help="supervised updates of the fresh actor"
    )
    ap.add_argument("--batch", type=int, default=32, help="episodes per update")
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument(
        "--target",
        choices=("reference", "teacher", "phase"),
        default="reference",
        help="what the fresh actor learns: the reference's actions everywhere; the "
        "reference's before the contact and the teacher's after it; or the phase "
        "(every action component -1 before the first contact, +1 from it on)",
    )
    ap.add_argument(
        "--phase-threshold",
        type=float,
        default=None,
        help="for --target phase: the phase flips at the first step whose mean contact "
        "force on an element exceeds this, N (default: the env's own phase)",
    )
    ap.add_argument(
        "--env-config",
        help="an arm config file (YAML) in place of the run's: the reference's search on "
        "other objects",
    )
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    if args.envs - max(1, args.envs // 5) < args.batch:
        ap.error(f"--envs {args.envs} leaves fewer training episodes than --batch {args.batch}")
    from jaxiil.agents.program import read_run_config

    cfg = read_run_config(args.run)
    reference, _ = restore_actor(args.run / "exploration" / "checkpoints")
    nets, xs, ref, teach, active, force = collect(
        cfg, reference, args.envs, args.seed, args.env_config
    )
    scale = {
        "input_abs_max": float(np.abs(xs).max()),
        "input_std_per_component_max": float(xs.reshape(-1, xs.shape[-1]).std(0).max()),
        "input_std_per_component_min": float(xs.reshape(-1, xs.shape[-1]).std(0).min()),
    }
    contact = force_after_contact(force, active)
    replay_gap = float(
        np.abs(np.asarray(actions_along(nets, reference, jnp.asarray(xs))) - ref).max()
    )
    n_test = max(1, args.envs // 5)
    train, test = slice(n_test, None), slice(0, n_test)
    after = phase_from(active, force, args.phase_threshold)
    if args.target == "reference":
        target = ref
    elif args.target == "teacher":
        target = np.where(active[..., None], teach, ref)
    else:
        target = np.broadcast_to(np.where(after, 1.0, -1.0)[..., None], ref.shape)
    x_tr, y_tr = jnp.asarray(xs[:, train]), jnp.asarray(target[:, train])
    x_te = jnp.asarray(xs[:, test])

    def held(pred):
        pred = np.asarray(pred)
        if args.target != "phase":
            return errors(pred, ref[:, test], teach[:, test], active[:, test])
        # the phase read off the first component's sign, against the true phase
        return phase_reading(pred[..., 0] > 0, after[:, test])

    result = {
        "episodes": args.envs,
        "held_out": n_test,
        "scale": scale,
        "reference_replay_max_abs_gap": replay_gap,
        "target": args.target,
        "contact_force_by_steps_after_contact": contact,
        "phase_threshold_N": args.phase_threshold,
        "env_config": args.env_config,
    }
    if args.target == "phase":
        result["clock_baseline_held_out"] = clock_reading(after[:, test])
    result["iip_held_out"] = None  # the run's IIP against the same targets (no phase output)
    if args.target != "phase" and (args.run / "iil" / "checkpoints").is_dir():
        iip, _ = restore_actor(args.run / "iil" / "checkpoints")
        result["iip_held_out"] = held(actions_along(nets, iip, x_te))

    params = nets.init_actor(jax.random.PRNGKey(args.seed))
    opt = optax.adam(args.lr)
    opt_state = opt.init(params)

    def loss_fn(p, x, y):
        return jnp.mean(jnp.square(actions_along(nets, p, x) - y))

    @jax.jit
    def update(p, s, key):
        idx = jax.random.choice(key, x_tr.shape[1], (args.batch,), replace=False)
        loss, g = jax.value_and_grad(loss_fn)(p, x_tr[:, idx], y_tr[:, idx])
        upd, s = opt.update(g, s, p)
        return optax.apply_updates(p, upd), s, loss

    predict = jax.jit(lambda p: actions_along(nets, p, x_te))
    curve = []
    key = jax.random.PRNGKey(args.seed + 1)
    for i in range(1, args.updates + 1):
        key, k = jax.random.split(key)
        params, opt_state, loss = update(params, opt_state, k)
        if i in (1, 100, 300) or i % 500 == 0 or i == args.updates:
            curve.append({"update": i, "train_loss": float(loss), **held(predict(params))})
            if not args.json:
                print(json.dumps(curve[-1]), flush=True)
    result["fresh_actor"] = curve
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()

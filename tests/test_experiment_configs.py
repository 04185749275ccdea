"""Every shipped config and scenario loads and validates (a typo there is caught before a run)."""

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# every training config shipped (a YAML with a `loop` section; the arm, rod and robot files
# have none), so that a new one cannot be left out of the check
TRAIN_CONFIGS = sorted(
    p.stem
    for p in (ROOT / "experiments" / "configs").glob("*.yaml")
    if any(line.startswith("loop:") for line in p.read_text().splitlines())
)


def test_the_config_list_holds_the_issue_configs_and_not_the_arm_files():
    assert {"quick", "iil", "rsac", "mlp_sac", "toy_memory"} <= set(TRAIN_CONFIGS)
    assert not any(n.startswith(("arm_", "robot")) for n in TRAIN_CONFIGS)


def test_the_config_index_names_every_shipped_config():
    """experiments/configs/README.md is where a newcomer finds a config: each YAML there is named
    in it (by its file name or a glob such as `cpu_long_*.yaml`), and everything it names exists."""
    import fnmatch
    import re

    folder = ROOT / "experiments" / "configs"
    named = re.findall(r"`([\w*.-]+\.yaml)`", (folder / "README.md").read_text())
    shipped = sorted(p.name for p in folder.glob("*.yaml"))
    assert [n for n in shipped if not any(fnmatch.fnmatch(n, pat) for pat in named)] == []
    assert [pat for pat in named if not fnmatch.filter(shipped, pat)] == []


@pytest.mark.parametrize("name", TRAIN_CONFIGS)
def test_training_configs_validate_and_name_a_registered_env(name, monkeypatch):
    from jaxiil.agents import envs
    from jaxiil.agents.config import load_config

    monkeypatch.chdir(ROOT)  # the arm configs name their env file relative to the repository
    cfg = load_config(ROOT / "experiments" / "configs" / f"{name}.yaml")
    assert cfg.env.name in envs._REGISTRY
    assert cfg.loop.num_envs >= 1


def test_the_long_and_no_contact_runs_differ_from_the_base_run_only_as_they_say(monkeypatch):
    """cpu_sturdy_iil_touch_graze_long.yaml is the base run trained longer (only what
    `--resume` may change differs, so a base run resumes into it); _nocontact.yaml is the long
    run without the contact reward and shorter (session 26)."""
    import dataclasses

    from jaxiil.agents.config import load_config

    monkeypatch.chdir(ROOT)
    base, long, nocontact = (
        load_config(ROOT / "experiments" / "configs" / f"cpu_sturdy_iil_touch_graze{n}.yaml")
        for n in ("", "_long", "_nocontact")
    )
    assert long.loop.iil_iters == 4 * base.loop.iil_iters
    keep = {"iil_iters": base.loop.iil_iters, "keep_checkpoints": base.loop.keep_checkpoints}
    assert dataclasses.replace(long.loop, **keep) == base.loop
    assert dataclasses.replace(long, loop=base.loop) == base
    rewards = dict(nocontact.env.kwargs["rewards"])
    assert rewards.pop("contact") == 0.0 and dict(long.env.kwargs["rewards"]).pop("contact") > 0
    assert rewards == {k: v for k, v in long.env.kwargs["rewards"].items() if k != "contact"}
    assert base.loop.iil_iters < nocontact.loop.iil_iters < long.loop.iil_iters
    same = dataclasses.replace(nocontact.loop, iil_iters=long.loop.iil_iters)
    assert dataclasses.replace(nocontact, env=long.env, loop=same) == long


def test_the_fade_run_is_the_long_run_with_the_grasp_term_faded_from_a_checkpoint_of_it(
    monkeypatch,
):
    """cpu_sturdy_iil_touch_graze_fade.yaml is the long run with Eq. 1's grasp weight falling
    to 0 from a checkpoint at its peak on (session 27), stopped sooner: only keys that
    `--resume` may change at that checkpoint differ, so a long run branches into it there;
    _fade_early.yaml is the same fall from an earlier checkpoint, _fade_tenth.yaml and
    _fade_fifth.yaml to a tenth and a fifth, and _fade_tenth_average.yaml is the tenth with the
    actor's moving average kept."""
    import dataclasses

    from jaxiil.agents.config import load_config

    monkeypatch.chdir(ROOT)
    fade, long = (
        load_config(ROOT / "experiments" / "configs" / f"cpu_sturdy_iil_touch_graze{n}.yaml")
        for n in ("_fade", "_long")
    )
    assert long.iil.grasp_decay == "none" and fade.iil.grasp_decay == "linear"
    assert fade.iil.grasp_final_weight == 0.0 and fade.iil.grasp_weight == long.iil.grasp_weight
    plain = dataclasses.replace(
        fade.iil, grasp_decay="none", grasp_decay_start=0, grasp_decay_env_steps=None
    )
    assert plain == long.iil
    loop = dataclasses.replace(fade.loop, iil_iters=long.loop.iil_iters)
    assert dataclasses.replace(fade, iil=long.iil, loop=loop) == long
    per_iter = fade.loop.num_envs * fade.loop.steps_per_iter
    start, length = fade.iil.grasp_decay_start, fade.iil.grasp_decay_env_steps
    assert start % (fade.loop.checkpoint_every * per_iter) == 0  # at a checkpoint
    assert start // per_iter == 3500  # the long runs' peak (session 26)
    assert (start + length) // per_iter < fade.loop.iil_iters  # the fall ends well within the run
    # _fade_early.yaml: the same fall, started at iteration 2000
    early = load_config(
        ROOT / "experiments" / "configs" / "cpu_sturdy_iil_touch_graze_fade_early.yaml"
    )
    assert early.iil.grasp_decay_start // per_iter == 2000
    assert early.iil.grasp_decay_start % (early.loop.checkpoint_every * per_iter) == 0
    same = dataclasses.replace(early.iil, grasp_decay_start=fade.iil.grasp_decay_start)
    assert dataclasses.replace(early, iil=same) == fade
    # _fade_tenth.yaml: the same fall, to a tenth of the weight instead of to 0 (session 28)
    tenth = load_config(
        ROOT / "experiments" / "configs" / "cpu_sturdy_iil_touch_graze_fade_tenth.yaml"
    )
    assert tenth.iil.grasp_final_weight == pytest.approx(fade.iil.grasp_weight / 10)
    same = dataclasses.replace(tenth.iil, grasp_final_weight=0.0)
    assert dataclasses.replace(tenth, iil=same) == fade
    # _fade_fifth.yaml: the same fall, to a fifth of the weight (session 29)
    fifth = load_config(
        ROOT / "experiments" / "configs" / "cpu_sturdy_iil_touch_graze_fade_fifth.yaml"
    )
    assert fifth.iil.grasp_final_weight == pytest.approx(fade.iil.grasp_weight / 5)
    same = dataclasses.replace(fifth.iil, grasp_final_weight=0.0)
    assert dataclasses.replace(fifth, iil=same) == fade
    # _fade_tenth_average.yaml: the tenth with the actor's moving average, trained longer
    # (session 30); both keys may change at any resume (`program.resume_changes`), so a tenth
    # run branches into it at any checkpoint
    from jaxiil.agents import program

    average = load_config(
        ROOT / "experiments" / "configs" / "cpu_sturdy_iil_touch_graze_fade_tenth_average.yaml"
    )
    assert average.sac.uses_actor_average and not tenth.sac.uses_actor_average
    assert average.loop.iil_iters > tenth.loop.iil_iters
    sac = dataclasses.replace(average.sac, actor_average_decay=0.0)
    loop = dataclasses.replace(average.loop, iil_iters=tenth.loop.iil_iters)
    assert dataclasses.replace(average, sac=sac, loop=loop) == tenth
    for key in ("sac.actor_average_decay", "loop.iil_iters"):
        assert program.resume_changes(key, {"exploration", "iil"})


def test_the_pressing_search_differs_from_the_firm_run_only_in_its_search(monkeypatch):
    """cpu_press_iil.yaml is cpu_firm_iil.yaml with the search paid for its first firm push,
    less than it pays for toppling the object, with as many updates as cpu_touch_iil.yaml's."""
    import dataclasses

    from jaxiil.agents.config import load_config

    monkeypatch.chdir(ROOT)
    press, firm, touch = (
        load_config(ROOT / "experiments" / "configs" / f"{n}.yaml")
        for n in ("cpu_press_iil", "cpu_firm_iil", "cpu_touch_iil")
    )
    press_rewards = dict(press.env.kwargs["rewards"])
    firm_rewards = dict(firm.env.kwargs["rewards"])
    bonus = press_rewards.pop("exploration_encounter")
    assert 0.0 < bonus < press_rewards["exploration_knock_over"]
    assert press_rewards == firm_rewards and "exploration_encounter" not in firm_rewards
    assert press.env.kwargs["config"] == firm.env.kwargs["config"]
    for section in ("network", "replay", "sac", "iil", "guide"):
        assert getattr(press, section) == getattr(firm, section), section
    same_length = dataclasses.replace(press.loop, exploration_iters=firm.loop.exploration_iters)
    assert same_length == firm.loop
    updates = press.loop.exploration_iters * press.loop.updates_per_iter
    assert updates == touch.loop.exploration_iters * touch.loop.updates_per_iter


@pytest.mark.parametrize(
    "oracle_name, control_name",
    [
        ("cpu_oracle_iil", "cpu_stable_iil"),
        ("cpu_sturdy_iil_touch_graze_phase", "cpu_sturdy_iil_touch_graze"),
    ],
)
def test_the_phase_oracle_runs_differ_from_their_control_only_in_the_oracle(
    oracle_name, control_name, monkeypatch
):
    from jaxiil.agents.config import load_config

    monkeypatch.chdir(ROOT)
    oracle, control = (
        load_config(ROOT / "experiments" / "configs" / f"{n}.yaml")
        for n in (oracle_name, control_name)
    )
    options = dict(oracle.env.kwargs)
    assert options.pop("sensors") == {"phase_oracle": True}
    assert options == dict(control.env.kwargs)
    for section in ("network", "replay", "sac", "iil", "guide", "loop"):
        assert getattr(oracle, section) == getattr(control, section), section


def differs_only_in(name, base, section, field, values, monkeypatch):
    """Load two training configs and check that `section.field` is `values` (in name, in base)
    and that nothing else of the configs differs."""
    import dataclasses

    from jaxiil.agents.config import load_config

    monkeypatch.chdir(ROOT)
    a, b = (load_config(ROOT / "experiments" / "configs" / f"{n}.yaml") for n in (name, base))
    assert (getattr(getattr(a, section), field), getattr(getattr(b, section), field)) == values
    assert dataclasses.replace(getattr(a, section), **{field: values[1]}) == getattr(b, section)
    assert a.env == b.env
    for other in ("network", "replay", "sac", "iil", "guide", "loop"):
        if other != section:
            assert getattr(a, other) == getattr(b, other), other


@pytest.mark.parametrize(
    "imitation, base",
    [("cpu_oracle_iil_imit", "cpu_oracle_iil"), ("cpu_sturdy_iil_imit", "cpu_sturdy_iil")],
)
def test_the_imitation_runs_differ_from_their_base_only_in_the_grasp_weight(
    imitation, base, monkeypatch
):
    differs_only_in(imitation, base, "iil", "grasp_weight", (0.05, 1.0), monkeypatch)


@pytest.mark.parametrize(
    "cold, base",
    [
        ("cpu_oracle_iil_imit_cold", "cpu_oracle_iil_imit"),
        ("cpu_sturdy_iil_imit_cold", "cpu_sturdy_iil_imit"),
    ],
)
def test_the_cold_runs_differ_from_their_base_only_in_the_target_entropy(cold, base, monkeypatch):
    differs_only_in(cold, base, "sac", "target_entropy_scale", (3.0, 1.0), monkeypatch)


@pytest.mark.parametrize(
    "touch, base",
    [
        ("cpu_sturdy_iil_touch", "cpu_sturdy_iil_imit"),
        ("cpu_sturdy_iil_touch_graze", "cpu_sturdy_iil_imit_graze"),
    ],
)
def test_the_touch_runs_differ_from_the_sturdy_imitation_runs_only_in_their_teacher(
    touch, base, monkeypatch
):
    differs_only_in(
        touch, base, "guide", "policy", ("finger_touch_arm", "finger_oracle"), monkeypatch
    )


def test_the_init_run_differs_from_its_base_only_in_starting_from_the_reference(monkeypatch):
    differs_only_in(
        "cpu_sturdy_iil_touch_graze_init", "cpu_sturdy_iil_touch_graze", "iil",
        "init_from_reference", (True, False), monkeypatch,
    )  # fmt: skip


def test_the_root_run_differs_from_its_base_only_in_the_sweep_start(monkeypatch):
    differs_only_in(
        "cpu_sturdy_iil_touch_graze_root", "cpu_sturdy_iil_touch_graze", "guide", "root",
        (0.07, 0.05), monkeypatch,
    )  # fmt: skip


def test_the_base_estimate_run_differs_from_its_base_only_in_the_teacher(monkeypatch):
    differs_only_in(
        "cpu_sturdy_iil_touch_graze_base", "cpu_sturdy_iil_touch_graze", "guide", "policy",
        ("finger_touch", "finger_touch_arm"), monkeypatch,
    )  # fmt: skip


def test_the_decay_run_is_its_base_with_a_late_decay_from_a_checkpoint_of_it(monkeypatch):
    """cpu_sturdy_iil_touch_graze_decay.yaml is the touch-graze run with the rates falling over
    its last 1,125 iterations, from a start at a checkpoint, so that it branches off that run."""
    import dataclasses

    from jaxiil.agents.config import load_config

    monkeypatch.chdir(ROOT)
    decay, base = (
        load_config(ROOT / "experiments" / "configs" / f"{n}.yaml")
        for n in ("cpu_sturdy_iil_touch_graze_decay", "cpu_sturdy_iil_touch_graze")
    )
    assert base.sac.lr_decay == "none" and decay.sac.lr_decay == "cosine"
    plain = dataclasses.replace(
        decay.sac, lr_decay="none", lr_decay_start=0, lr_decay_env_steps=None
    )
    assert plain == base.sac
    assert dataclasses.replace(decay, sac=base.sac) == base
    loop = decay.loop
    per_iter = loop.num_envs * loop.steps_per_iter
    start, length = decay.sac.lr_decay_start, decay.sac.lr_decay_env_steps
    assert start % (loop.checkpoint_every * per_iter) == 0  # at a checkpoint
    assert start + length == loop.iil_iters * per_iter  # the fall ends with the stage
    # the base run keeps its newest checkpoints: the start is among those it leaves on disk
    assert start // per_iter > loop.iil_iters - loop.keep_checkpoints * loop.checkpoint_every


@pytest.mark.parametrize(
    "graze_name, push_name",
    [
        ("cpu_sturdy_iil_imit_graze", "cpu_sturdy_iil_imit"),
        ("cpu_sturdy_iil_touch_graze", "cpu_sturdy_iil_touch"),
    ],
)
def test_the_graze_runs_differ_from_the_sturdy_runs_only_in_when_the_encounter_starts(
    graze_name, push_name, monkeypatch
):
    import dataclasses

    from jaxiil.agents.config import load_config
    from jaxiil.arm import config as arm_config

    monkeypatch.chdir(ROOT)
    graze, push = (
        load_config(ROOT / "experiments" / "configs" / f"{n}.yaml") for n in (graze_name, push_name)
    )
    for section in ("network", "replay", "sac", "iil", "guide", "loop"):
        assert getattr(graze, section) == getattr(push, section), section
    assert {**graze.env.kwargs, "config": None} == {**push.env.kwargs, "config": None}
    arm_graze, arm_push = (arm_config.load(c.env.kwargs["config"]) for c in (graze, push))
    assert arm_graze.task.encounter_force == 0.0 and arm_push.task.encounter_force == 0.2
    assert dataclasses.replace(arm_graze.task, encounter_force=0.2) == arm_push.task
    for section in ("arm", "tendons", "base", "object", "sensors", "coverage", "rewards"):
        assert getattr(arm_graze, section) == getattr(arm_push, section), section


def test_the_sturdy_run_differs_from_the_firm_run_only_in_its_arm_file(monkeypatch):
    from jaxiil.agents.config import load_config

    monkeypatch.chdir(ROOT)
    sturdy, firm = (
        load_config(ROOT / "experiments" / "configs" / f"{n}.yaml")
        for n in ("cpu_sturdy_iil", "cpu_firm_iil")
    )
    options, firm_options = dict(sturdy.env.kwargs), dict(firm.env.kwargs)
    assert options.pop("config") == "experiments/configs/arm_sturdy_20s.yaml"
    assert firm_options.pop("config") == "experiments/configs/arm_firm_20s.yaml"
    assert options == firm_options
    for section in ("network", "replay", "sac", "iil", "guide", "loop"):
        assert getattr(sturdy, section) == getattr(firm, section), section


def test_the_paper_config_uses_the_paper_network():
    from jaxiil.agents.config import load_config

    cfg = load_config(ROOT / "experiments" / "configs" / "iil.yaml")
    assert tuple(cfg.network.gru_sizes) == (256, 256) and tuple(cfg.network.mlp_hidden) == (256,)
    rsac = load_config(ROOT / "experiments" / "configs" / "rsac.yaml")
    assert rsac.iil.start == 0.0 and rsac.iil.floor == 0.0
    mlp = load_config(ROOT / "experiments" / "configs" / "mlp_sac.yaml")
    assert tuple(mlp.network.gru_sizes) == () and tuple(mlp.network.critic_gru_sizes) == ()


def test_the_gentle_ablations_get_the_whole_budget_of_the_iip_and_its_reference():
    """The ablations of cpu_gentle_iil.yaml train as many env steps and updates as the IIP's
    iil stage and the cpu_touch_iil.yaml reference it is trained against, together."""
    from jaxiil.agents.config import load_config

    def budget(loop, iters):
        env_steps = iters * loop.num_envs * loop.steps_per_iter
        updates = (iters - loop.warmup_iters) * loop.updates_per_iter  # warm-up does not update
        return env_steps, updates

    configs = ROOT / "experiments" / "configs"
    reference = load_config(configs / "cpu_touch_iil.yaml").loop
    iip = load_config(configs / "cpu_gentle_iil.yaml").loop
    ref_steps, ref_updates = budget(reference, reference.exploration_iters)
    iip_steps, iip_updates = budget(iip, iip.iil_iters)
    for name in ("cpu_gentle_rsac", "cpu_gentle_mlp_sac"):
        cfg = load_config(configs / f"{name}.yaml")
        assert cfg.loop.exploration_iters == 0 and cfg.iil.start == 0.0 and cfg.iil.floor == 0.0
        steps, updates = budget(cfg.loop, cfg.loop.iil_iters)
        assert steps == ref_steps + iip_steps, name
        assert abs(updates - (ref_updates + iip_updates)) <= 0.01 * updates, name


def test_shipped_rod_scenarios_validate():
    from jaxiil.rod.scenario import load_scenario

    for path in sorted((ROOT / "experiments" / "scenarios").glob("*.yaml")):
        scenario = load_scenario(str(path))
        assert scenario.sim.n_saves >= 1


def test_shipped_arm_configs_load_and_the_stable_objects_resist_a_firm_push_low_down():
    from jaxiil.arm import config as arm_config

    loaded = {
        p.stem: arm_config.load(p)
        for p in sorted((ROOT / "experiments" / "configs").glob("arm_*.yaml"))
    }
    assert {"arm_default", "arm_graspable_20s", "arm_stable_20s", "arm_firm_20s"} <= set(loaded)

    # what arm_stable_20s.yaml's header claims, from statics: a horizontal push at 0.1 m must
    # be over five times as strong to topple its lightest, narrowest object (F h > m g r) as for
    # arm_graspable_20s.yaml's, and over 1 N to slide it (F > mu m g)
    def topple_and_slide(obj):
        m, r = min(obj.mass), min(obj.radius)
        return m * 9.81 * r / 0.1, obj.ground_friction * m * 9.81

    stable, light = loaded["arm_stable_20s"].object, loaded["arm_graspable_20s"].object
    assert topple_and_slide(stable)[0] > 5 * topple_and_slide(light)[0]
    assert topple_and_slide(stable)[1] > 1.0 > 0.3 > topple_and_slide(light)[1]
    # ... and the caution its header adds (session 15): pushed at the raised finger's height
    # (~0.24 m and up), even the heaviest, widest of them topples under the 0.3 N push
    heaviest = max(stable.mass) * 9.81 * max(stable.radius) / 0.24
    assert 0.15 < heaviest < 0.3
    firm = loaded["arm_firm_20s"].task
    assert firm.encounter_force == 0.3 and firm.contact_threshold == 0.01
    assert loaded["arm_firm_20s"].object == stable  # the same objects: only the encounter differs

    # arm_sturdy_20s.yaml's header (session 16): pushed at the raised finger's height (0.26 m),
    # its lightest, narrowest object needs more than the 0.2 N push that starts its encounter,
    # where every one of arm_stable_20s.yaml's topples below it; sliding needs over 2 N
    sturdy = loaded["arm_sturdy_20s"]
    weakest = min(sturdy.object.mass) * 9.81 * min(sturdy.object.radius) / 0.26
    assert weakest > sturdy.task.encounter_force == 0.2
    assert max(stable.mass) * 9.81 * max(stable.radius) / 0.26 < 0.2
    assert sturdy.object.ground_friction * min(sturdy.object.mass) * 9.81 > 2.0
    assert (
        sturdy.arm == loaded["arm_stable_20s"].arm
        and sturdy.tendons == loaded["arm_stable_20s"].tendons
    )


def test_the_reading_run_is_its_base_with_the_phase_head(monkeypatch):
    """cpu_sturdy_iil_touch_graze_read.yaml is the touch-graze run with an auxiliary phase
    reading loss, and nothing else: its reference (the exploration stage) is the base run's."""
    import dataclasses

    from jaxiil.agents.config import load_config

    monkeypatch.chdir(ROOT)
    read, base = (
        load_config(ROOT / "experiments" / "configs" / f"{n}.yaml")
        for n in ("cpu_sturdy_iil_touch_graze_read", "cpu_sturdy_iil_touch_graze")
    )
    assert base.iil.phase_reading_weight == 0.0 and read.iil.phase_reading_weight > 0
    assert dataclasses.replace(read, iil=base.iil) == base


def test_the_gated_run_is_the_reading_run_with_the_grasp_head(monkeypatch):
    """cpu_sturdy_iil_touch_graze_gate.yaml is the reading run with iil.phase_gate, and
    nothing else."""
    import dataclasses

    from jaxiil.agents.config import load_config

    monkeypatch.chdir(ROOT)
    gate, read = (
        load_config(ROOT / "experiments" / "configs" / f"{n}.yaml")
        for n in ("cpu_sturdy_iil_touch_graze_gate", "cpu_sturdy_iil_touch_graze_read")
    )
    assert gate.iil.phase_gate and not read.iil.phase_gate
    assert dataclasses.replace(gate.iil, phase_gate=False) == read.iil
    assert dataclasses.replace(gate, iil=read.iil) == read

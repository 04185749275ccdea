"""The training configuration: a typed, frozen dataclass tree loaded from YAML and validated.

Every section is a frozen dataclass with defaults; `load_config(path)` reads a YAML file,
`config_from_dict(d)` checks a mapping. Unknown keys, mistyped values and out-of-range values
raise `jaxiil.errors.InputError` naming the dotted key (e.g. `sac.gamma`) and what is allowed.
Derived values (sequence length, ...) are properties, never written back.

This module imports no JAX so that the command can validate a config before JAX starts.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from jaxiil.errors import InputError

Activation = Literal["relu", "tanh", "elu", "gelu"]
Schedule = Literal["linear", "cosine", "constant"]
# a late fall of a value (the learning rates, the grasp term's weight): its shape, or none
Decay = Literal["none", "linear", "cosine"]
StartState = Literal["stored", "zero"]
EnvKernel = Literal["auto", "xla", "native"]
GuidePolicy = Literal["none", "finger_oracle", "finger_blind", "finger_touch", "finger_touch_arm"]
TWO_TOUCH_TEACHERS = ("finger_touch", "finger_touch_arm")  # jaxiil.arm.touch_grasp's
GuideImitate = Literal["guided", "all"]
AnchorPhases = Literal["grasp", "all"]


@dataclass(frozen=True)
class EnvConfig:
    """`env: {name: ..., <options>}`: the registered env name and the options its factory takes."""

    name: str = "memory"
    options: tuple[tuple[str, Any], ...] = ()

    @property
    def kwargs(self) -> dict[str, Any]:
        return dict(self.options)


@dataclass(frozen=True)
class NetworkConfig:
    """Actor and twin-critic sizes. Empty `gru_sizes` gives a feedforward (MLP) network."""

    gru_sizes: tuple[int, ...] = (256, 256)
    mlp_hidden: tuple[int, ...] = (256,)
    critic_gru_sizes: tuple[int, ...] = (256, 256)
    critic_mlp_hidden: tuple[int, ...] = (256,)
    activation: Activation = "relu"
    prev_action: bool = False
    critic_privileged: bool = False
    log_std_min: float = -5.0
    log_std_max: float = 2.0


@dataclass(frozen=True)
class ReplayConfig:
    """The sequence replay: `capacity` stored sequences of `burn_in + steps_per_iter` steps."""

    capacity: int = 4096
    burn_in: int = 8
    start_state: StartState = "stored"


@dataclass(frozen=True)
class SACConfig:
    """Soft actor-critic hyperparameters (Haarnoja et al. 2018, with learned temperature)."""

    gamma: float = 0.99
    tau: float = 0.005
    actor_lr: float = 3e-4
    critic_lr: float = 3e-4
    alpha_lr: float = 3e-4
    init_alpha: float = 1.0
    batch_size: int = 64
    max_grad_norm: float = 10.0
    target_entropy_scale: float = 1.0
    reward_scale: float = 1.0
    # a late decay of the actor's and the critics' learning rates (jaxiil.agents.lr_schedule),
    # counted in each stage's own env steps: constant up to `lr_decay_start`, then falling
    # (linear or cosine) over `lr_decay_env_steps` to `lr_final_scale` times the rate, and
    # thereafter. The temperature's rate stays. "none": the rates stay constant throughout.
    lr_decay: Decay = "none"
    lr_decay_start: int = 0
    lr_decay_env_steps: int | None = None
    lr_final_scale: float = 0.1
    # an exponential moving average of the actor's weights, kept beside the actor and saved in
    # every checkpoint (jaxiil.agents.moving_average): after each iteration's U updates,
    # average <- decay**U * average + (1 - decay**U) * actor, `decay` counted per update. It
    # never enters training (the actor, critics and buffer are the same bit for bit); the
    # periodic evaluation also rolls it out (metrics.csv's eval_average_* columns) and
    # `--moving-average` exports or evaluates it. 0: none kept.
    actor_average_decay: float = 0.0

    @property
    def uses_actor_average(self) -> bool:
        """Whether a moving average of the actor is kept (`actor_average_decay` > 0)."""
        return self.actor_average_decay > 0

    @property
    def lr_decay_begins(self) -> float:
        """The stage env step from which the learning rates fall (inf without a decay): the
        updates before it are the same whatever the decay keys say."""
        return float("inf") if self.lr_decay == "none" else float(self.lr_decay_start)


@dataclass(frozen=True)
class IILConfig:
    """The IIL assignment schedule and objective weights (paper Eq. 1)."""

    schedule: Schedule = "linear"
    start: float = 1.0
    floor: float = 0.0
    # the decay's length, in gradient updates or in env steps collected in the stage (at most
    # one of the two; neither: 100,000 updates). Env steps keep a schedule's meaning when the
    # replay ratio or the window length changes, which reshapes the updates an env step buys.
    decay_updates: int | None = None
    decay_env_steps: int | None = None
    exploration_weight: float = 1.0
    grasp_weight: float = 1.0
    # beyond the paper: a late fall of the grasp (SAC) term's weight (jaxiil.agents.iil
    # .grasp_weight), counted in the stage's env steps: `grasp_weight` up to
    # `grasp_decay_start`, then falling (linear or cosine) over `grasp_decay_env_steps` to
    # `grasp_final_weight`, and thereafter. "none": the weight stays `grasp_weight` throughout.
    grasp_decay: Decay = "none"
    grasp_decay_start: int = 0
    grasp_decay_env_steps: int | None = None
    grasp_final_weight: float = 0.0
    init_from_reference: bool = False
    # beyond the paper: weight of an auxiliary loss that teaches the IIP's last GRU state to
    # predict the privileged phase (jaxiil.agents.phase_reading); 0: no such head
    phase_reading_weight: float = 0.0
    # beyond the paper: a second action head for the grasp phase, mixed in by the phase head's
    # reading (jaxiil.agents.phase_gate); needs phase_reading_weight > 0
    phase_gate: bool = False

    @property
    def grasp_decay_begins(self) -> float:
        """The stage env step from which the grasp term's weight falls (inf without a decay):
        the updates before it are the same whatever the grasp decay keys say."""
        return float("inf") if self.grasp_decay == "none" else float(self.grasp_decay_start)


@dataclass(frozen=True)
class GuideConfig:
    """A privileged teacher of the grasp phase, in the iil stage's collection only.

    Beyond the paper (docs/training.md, "The grasp guide"): in the first `envs` share of the
    training envs, once an episode has touched the object, `policy` acts instead of the IIP
    (`finger_oracle`: jaxiil.arm.scripted's grasp, which reads the object's true position,
    timed from the contact, its elbow rising `approach_steps` control steps after it;
    `finger_blind`: the same grasp on an estimate of the object's place that the IIP's own
    history determines, jaxiil.arm.scripted.blind_contact_teacher; `finger_touch`: a blind
    two-touch grasp, jaxiil.arm.touch_grasp, which finds the object again with the raised
    finger before it curls and ignores `approach_steps`; `finger_touch_arm`: the same, its first
    estimate from the touching part of the arm, as the IMUs give its shape). Its
    transitions go to the replay like any other (SAC is off-policy), and an imitation term of
    weight `imitation_weight` pulls the IIP's deterministic action towards the teacher's: on
    the steps it chose (`imitate: guided`), or on every step after a contact in every env,
    the IIP's own labelled with the teacher's action (`imitate: all`, DAgger).
    Evaluation never runs the guide, and the training metrics leave the guided envs out.
    `curl` is tendon 2's command at the end of every teacher's curl (scripted.FingerGrasp.curl,
    touch_grasp.TouchGrasp.curl): how tight the finger closes round the object. `root` is the
    two-touch teachers' own (touch_grasp.TouchGrasp.root): their sweep starts this far before
    the first touch's estimate along the raised finger, so it is about how far out along the
    finger the sweep meets the object; the other teachers refuse a value other than 0.05.
    """

    policy: GuidePolicy = "none"
    envs: float = 0.25
    imitation_weight: float = 1.0
    imitate: GuideImitate = "guided"
    approach_steps: int = 12
    curl: float = 0.65
    root: float = 0.05


@dataclass(frozen=True)
class FinetuneConfig:
    """An anchor for fine-tuning a trained policy (`jaxiil gap adapt`; beyond the paper).

    With `anchor_weight` > 0 the actor loss gains `anchor_weight <m_anchor l_anchor>`,
    `l_anchor = |pi_bar(h) - pi_bar_0(h_0)|^2 / N_a`: the fine-tuned actor's deterministic
    action pulled towards the frozen, simulation-trained actor's (the fine-tuning's starting
    point, each with its own recurrent state along the same observations, as Eq. 2 runs its
    reference), on the transitions after the first contact (`anchor_phases: grasp`, where a
    grasp guide's imitation term held the grasp during training) or on all (`all`). The
    default (weight 0) is the paper's plain fine-tuning; `jaxiil train` refuses a weight,
    since a training run has no trained policy to anchor to.
    """

    anchor_weight: float = 0.0
    anchor_phases: AnchorPhases = "grasp"


@dataclass(frozen=True)
class LoopConfig:
    """The compiled loop: envs, steps and updates per iteration, evaluation and checkpoints."""

    num_envs: int = 64
    steps_per_iter: int = 16
    updates_per_iter: int = 16
    warmup_iters: int = 4
    exploration_iters: int = 1000
    iil_iters: int = 1000
    eval_every: int = 50
    eval_envs: int = 64
    eval_steps: int = 100
    checkpoint_every: int = 50
    keep_checkpoints: int = 3
    shard_envs: bool = False
    # what runs an env's substeps where its step_batch offers a choice (the arm's): "auto"
    # the fused CPU kernel where it builds and JAX has one device, else XLA; "xla"/"native" force
    env_kernel: EnvKernel = "auto"
    progress: bool = True


@dataclass(frozen=True)
class TrainConfig:
    """The whole run."""

    seed: int = 0
    env: EnvConfig = field(default_factory=EnvConfig)
    network: NetworkConfig = field(default_factory=NetworkConfig)
    replay: ReplayConfig = field(default_factory=ReplayConfig)
    sac: SACConfig = field(default_factory=SACConfig)
    iil: IILConfig = field(default_factory=IILConfig)
    guide: GuideConfig = field(default_factory=GuideConfig)
    finetune: FinetuneConfig = field(default_factory=FinetuneConfig)
    loop: LoopConfig = field(default_factory=LoopConfig)

    @property
    def seq_len(self) -> int:
        """Length of a stored sequence: the burn-in prefix plus one iteration's new steps."""
        return self.replay.burn_in + self.loop.steps_per_iter

    @property
    def uses_reference(self) -> bool:
        """Whether the iil stage needs the frozen exploration policy at all.

        It does when it starts from the reference's weights, or when some pre-contact
        transitions go to the reference-guided loss (Eq. 2) with a weight: the share of them
        is at most `iil.start` (the schedules fall from start to floor <= start).
        """
        i = self.iil
        return i.init_from_reference or (i.exploration_weight > 0 and i.start > 0)

    @property
    def uses_guide(self) -> bool:
        """Whether the iil stage's collection has a grasp guide (`guide` section)."""
        return self.guide.policy != "none" and self.guide.envs > 0

    @property
    def uses_anchor(self) -> bool:
        """Whether the actor loss has the fine-tuning anchor (`finetune` section): then a
        frozen copy of the starting actor runs beside it (collection and losses)."""
        return self.finetune.anchor_weight > 0

    @property
    def reads_phase(self) -> bool:
        """Whether the iil stage's actor learns to read the phase (`iil.phase_reading_weight`)."""
        return self.iil.phase_reading_weight > 0

    @property
    def gates_phase(self) -> bool:
        """Whether the iil stage's actor has a grasp head gated by its phase reading
        (`iil.phase_gate`)."""
        return self.iil.phase_gate

    @property
    def stages(self) -> tuple[str, ...]:
        """The stages a run of this config trains by default: the exploration reference only
        where the iil stage uses it (the SAC ablations train the iil stage alone)."""
        return ("exploration", "iil") if self.uses_reference else ("iil",)


# (section, key) -> (check, message) for values whose type alone is not enough
_POSITIVE_INT = ("must be >= 1", lambda v: v >= 1)
_NONNEG_INT = ("must be >= 0", lambda v: v >= 0)
_RANGES: dict[str, tuple[str, Any]] = {
    "sac.gamma": ("must be in [0, 1)", lambda v: 0.0 <= v < 1.0),
    "sac.tau": ("must be in (0, 1]", lambda v: 0.0 < v <= 1.0),
    "sac.actor_lr": ("must be > 0", lambda v: v > 0),
    "sac.critic_lr": ("must be > 0", lambda v: v > 0),
    "sac.alpha_lr": ("must be >= 0", lambda v: v >= 0),
    "sac.init_alpha": ("must be > 0", lambda v: v > 0),
    "sac.batch_size": _POSITIVE_INT,
    "sac.max_grad_norm": ("must be > 0", lambda v: v > 0),
    "sac.lr_decay_start": _NONNEG_INT,
    "sac.lr_decay_env_steps": _POSITIVE_INT,
    "sac.lr_final_scale": ("must be in [0, 1]", lambda v: 0.0 <= v <= 1.0),
    "sac.actor_average_decay": ("must be in [0, 1)", lambda v: 0.0 <= v < 1.0),
    "iil.start": ("must be in [0, 1]", lambda v: 0.0 <= v <= 1.0),
    "iil.floor": ("must be in [0, 1]", lambda v: 0.0 <= v <= 1.0),
    "iil.decay_updates": _POSITIVE_INT,
    "iil.decay_env_steps": _POSITIVE_INT,
    "iil.exploration_weight": ("must be >= 0", lambda v: v >= 0),
    "iil.grasp_weight": ("must be >= 0", lambda v: v >= 0),
    "iil.grasp_decay_start": _NONNEG_INT,
    "iil.grasp_decay_env_steps": _POSITIVE_INT,
    "iil.grasp_final_weight": ("must be >= 0", lambda v: v >= 0),
    "iil.phase_reading_weight": ("must be >= 0", lambda v: v >= 0),
    "guide.envs": ("must be in [0, 1]", lambda v: 0.0 <= v <= 1.0),
    "guide.imitation_weight": ("must be >= 0", lambda v: v >= 0),
    "guide.approach_steps": _POSITIVE_INT,
    "guide.curl": ("must be in [-1, 1]", lambda v: -1.0 <= v <= 1.0),
    "guide.root": ("must be in (0, 0.2] m", lambda v: 0.0 < v <= 0.2),
    "finetune.anchor_weight": ("must be >= 0", lambda v: v >= 0),
    "replay.capacity": _POSITIVE_INT,
    "replay.burn_in": _NONNEG_INT,
    "loop.num_envs": _POSITIVE_INT,
    "loop.steps_per_iter": _POSITIVE_INT,
    "loop.updates_per_iter": _NONNEG_INT,
    "loop.warmup_iters": _POSITIVE_INT,
    "loop.exploration_iters": _NONNEG_INT,
    "loop.iil_iters": _NONNEG_INT,
    "loop.eval_every": _NONNEG_INT,
    "loop.eval_envs": _POSITIVE_INT,
    "loop.eval_steps": _POSITIVE_INT,
    "loop.checkpoint_every": _POSITIVE_INT,
    "loop.keep_checkpoints": _POSITIVE_INT,
}


def _check_value(path: str, tp: Any, value: Any) -> Any:
    """Convert a YAML value to the annotated type, or raise InputError naming `path`."""
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        return _build(tp, value, path)
    if origin is Literal:
        choices = typing.get_args(tp)
        if value not in choices:
            raise InputError(f"{path}: {value!r} is not one of {', '.join(map(str, choices))}")
        return value
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        (inner,) = [a for a in args if a is not type(None)]
        return _check_value(path, inner, value)
    if origin is tuple:
        inner = typing.get_args(tp)[0]
        if not isinstance(value, list | tuple):
            raise InputError(f"{path}: expected a list, got {type(value).__name__} {value!r}")
        return tuple(_check_value(f"{path}[{i}]", inner, v) for i, v in enumerate(value))
    if tp is bool:
        if not isinstance(value, bool):
            raise InputError(f"{path}: expected true or false, got {value!r}")
        return value
    if tp is int:
        # bool is an int in python; a YAML `true` where a count is expected is a mistake
        if isinstance(value, bool) or not isinstance(value, int):
            raise InputError(f"{path}: expected an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise InputError(f"{path}: expected a number, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise InputError(f"{path}: expected a string, got {value!r}")
        return value
    raise TypeError(f"config type {tp!r} at {path} is not supported")  # a bug here, not the user's


def _build(cls: type, data: Any, path: str) -> Any:
    where = path or "config"
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise InputError(f"{where}: expected a mapping, got {type(data).__name__}")
    if cls is EnvConfig:
        if "name" not in data or not isinstance(data["name"], str):
            raise InputError(f"{where}.name: a string naming a registered env is required")
        options = tuple(sorted((str(k), v) for k, v in data.items() if k != "name"))
        return EnvConfig(name=data["name"], options=options)
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    unknown = [k for k in data if k not in names]
    if unknown:
        prefix = f"{path}." if path else ""
        raise InputError(
            f"unknown key {prefix}{unknown[0]}; allowed keys in {where}: {', '.join(names)}"
        )
    kwargs = {}
    for key, value in data.items():
        sub = f"{path}.{key}" if path else key
        kwargs[key] = _check_value(sub, hints[key], value)
        if sub in _RANGES and kwargs[key] is not None:  # None: an optional key left unset
            msg, ok = _RANGES[sub]
            if not ok(kwargs[key]):
                raise InputError(f"{sub}: {msg}, got {kwargs[key]!r}")
    return cls(**kwargs)


def _check_cross(cfg: TrainConfig) -> None:
    if cfg.loop.steps_per_iter < cfg.replay.burn_in:
        raise InputError(
            f"loop.steps_per_iter ({cfg.loop.steps_per_iter}) must be >= replay.burn_in "
            f"({cfg.replay.burn_in}): consecutive stored sequences overlap by the burn-in"
        )
    if cfg.iil.decay_updates is not None and cfg.iil.decay_env_steps is not None:
        raise InputError(
            "iil.decay_updates and iil.decay_env_steps are both set: the schedule's length is "
            "counted in one of them; remove the other"
        )
    if cfg.sac.lr_decay != "none" and cfg.sac.lr_decay_env_steps is None:
        raise InputError(
            f"sac.lr_decay is {cfg.sac.lr_decay}: sac.lr_decay_env_steps (how many env steps "
            "the learning rates take to fall) is required"
        )
    if cfg.iil.grasp_decay != "none" and cfg.iil.grasp_decay_env_steps is None:
        raise InputError(
            f"iil.grasp_decay is {cfg.iil.grasp_decay}: iil.grasp_decay_env_steps (how many env "
            "steps the grasp term's weight takes to fall) is required"
        )
    if cfg.iil.floor > cfg.iil.start:
        raise InputError(f"iil.floor ({cfg.iil.floor}) must be <= iil.start ({cfg.iil.start})")
    if cfg.guide.root != GuideConfig.root and cfg.guide.policy not in TWO_TOUCH_TEACHERS:
        raise InputError(
            f"guide.root ({cfg.guide.root}) is the sweep start of the two-touch teachers "
            f"({', '.join(TWO_TOUCH_TEACHERS)}); guide.policy {cfg.guide.policy} has none"
        )
    if cfg.reads_phase and not cfg.network.gru_sizes:
        raise InputError(
            f"iil.phase_reading_weight ({cfg.iil.phase_reading_weight}) reads the phase off the "
            "actor's recurrent state, and network.gru_sizes is empty (a feedforward actor has "
            "none): set it to 0 or give the actor GRU layers"
        )
    if cfg.gates_phase and not cfg.reads_phase:
        raise InputError(
            "iil.phase_gate mixes in the grasp head by the phase head's reading, and "
            "iil.phase_reading_weight is 0 (no phase head is trained): give it a weight > 0 "
            "or set iil.phase_gate to false"
        )
    if cfg.network.log_std_min >= cfg.network.log_std_max:
        raise InputError("network.log_std_min must be < network.log_std_max")
    for key in ("gru_sizes", "mlp_hidden", "critic_gru_sizes", "critic_mlp_hidden"):
        if any(v < 1 for v in getattr(cfg.network, key)):
            raise InputError(f"network.{key}: every size must be >= 1")


def config_from_dict(data: dict[str, Any]) -> TrainConfig:
    """Validate a mapping (as read from YAML) into a `TrainConfig`."""
    cfg = _build(TrainConfig, data, "")
    _check_cross(cfg)
    return cfg


def load_config(path: str | Path) -> TrainConfig:
    """Read and validate a YAML config file.

    Raises:
        InputError: the file is missing, not YAML, or has an unknown, mistyped or bad key.
    """
    import yaml

    from jaxiil.yamlio import Loader as YamlLoader

    path = Path(path)
    if not path.is_file():
        raise InputError(f"config file {path} does not exist")
    try:
        data = yaml.load(path.read_text(), Loader=YamlLoader)
    except yaml.YAMLError as err:
        raise InputError(f"config file {path} is not valid YAML: {err}") from None
    try:
        return config_from_dict(data or {})
    except InputError as err:
        raise InputError(f"{path}: {err}") from None


def config_to_dict(cfg: Any) -> Any:
    """The plain (JSON/YAML-able) form of a config tree; `config_from_dict` inverts it."""
    if isinstance(cfg, EnvConfig):
        return {"name": cfg.name, **cfg.kwargs}
    if dataclasses.is_dataclass(cfg):
        return {f.name: config_to_dict(getattr(cfg, f.name)) for f in dataclasses.fields(cfg)}
    if isinstance(cfg, tuple):
        return [config_to_dict(v) for v in cfg]
    return cfg


def _merge(base: dict[str, Any], update: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in update.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict) and key != "env":
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def replace(cfg: TrainConfig, **sections: Any) -> TrainConfig:
    """A validated copy of `cfg` with keys overridden, e.g. `replace(cfg, loop={"num_envs": 4})`.

    Section mappings are merged key by key; `env` is replaced as a whole.
    """
    return config_from_dict(_merge(config_to_dict(cfg), sections))

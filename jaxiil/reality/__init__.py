"""The sim-to-real gap: the reality model, the gap's diagnosis and its self-check.

Modules (import them directly; this package imports nothing heavy):

- `effects`: the library of unmodelled effects (names, units, ranges, parsing);
- `effect_params`: their resolved, traceable form (`EffectParams`, `resolve`);
- `model`: `RealityEnv(base_env, effects, seed)`, the gymnax-style reality model, and
  `rollout` / `batched_rollout` for open-loop trials;
- `sensing`, `actuation`, `physics`, `madgwick`, `rotations`: the effects' mechanics;
- `trials`: the small trial setup and its action design; `simulate`: trial logs from the model;
- `replay`, `diagnose`, `report`: `jaxiil gap diagnose`; `selfcheck`: `jaxiil gap selfcheck`;
- `mapper`, `finetune`: the paper's two-stage adaptation.
"""

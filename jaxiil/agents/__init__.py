"""The learner: recurrent SAC, the IIL objective, sequence replay and the compiled training loop.

Modules (one concept a file): `config` (typed frozen YAML config), `envs` (env registry,
`register_env`), `toy_tasks`, `networks` (GRU actor, twin recurrent critics), `distributions`
(tanh-Gaussian), `replay` (device ring buffer of sequences), `losses` (SAC + Eq. 1-3), `iil`
(assignment masks and schedule), `train` (collect, sgd_step, train_step, iterate), `program`
(stages, checkpoints, logs), `checkpoint` (orbax), `metrics` (CSV, plot), `export`
(policy.npz), `command` / `export_command` (`jaxiil train` / `jaxiil export`).

Design choices:

- Inputs are the observation only by default (`network.prev_action: false`): the paper's IIP
  is `h_k = f(o_k, h_{k-1})`; the deployed policy is deterministic, so its past actions are a
  function of its own history and add nothing there, while during training the sampled
  action noise is already visible in the next IMU observations. The flag (and the export's
  `prev_action`) is kept for experiments; the tests train with it on and off.
- Replay stores the recurrent state entering each sequence and replays a burn-in under
  stop_gradient (R2D2), rather than whole episodes from zero: episodes of the arm are long
  (hundreds of control steps), and fixed windows keep the buffer, the batches and the compiled
  shapes independent of the episode length. `replay.start_state: zero` starts every window
  from zero (the burn-in still warms it up) for comparison. Whole-episode windows are the
  case `loop.steps_per_iter` = the episode's length with `replay.burn_in: 0`: the envs start
  together and run fixed-length episodes, so each stored sequence is one episode
  (`experiments/configs/cpu_careful_iil_ep.yaml`).

Nothing is imported here on purpose, so that `jaxiil --help` and the command modules stay fast:
import the concept you need from its module.
"""

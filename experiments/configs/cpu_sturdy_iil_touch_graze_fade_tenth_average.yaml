# cpu_sturdy_iil_touch_graze_fade_tenth.yaml with a moving average of the actor's weights kept
# through training (sac.actor_average_decay 0.9999 per update: a mean age of 10000 updates,
# 1250 iterations) and trained to 12000 iterations. Why: the mean of several checkpoints'
# weights lifts more often than one checkpoint (sessions 21, 29, 30); the moving average carries
# that along at every iteration, needs no checkpoints kept to average, and is rolled out beside
# the actor at each evaluation (metrics.csv eval_average_*). It never enters training: up to the
# average, this run is the tenth's, bit for bit, and the key may be switched on at any resume,
# so a tenth run branches into it at any checkpoint.
# Result (docs/results.md, session 30; the tenth's five runs branched at 9000 with the average
# started there): at 12000 the average lifts 21.0 % of the grid and 20.4 % of fresh placements
# (the mean of the last 24 checkpoints: 18.7 %, 19.0 %; of six: 14.8 %, 15.1 %; the checkpoint:
# 12.7 %, 14.6 %); over 11000-12000 it lifts 18.6 % of the grid, as the mean of 24 does. At
# 0.9996 (a mean age of 2500 updates) it lifted as often as the mean of six. The README's best
# recipe; from scratch:
#   jaxiil train --config experiments/configs/cpu_touch_iil.yaml --seed S --stage exploration --out REF
#   jaxiil train --config experiments/configs/cpu_sturdy_iil_touch_graze_fade_tenth_average.yaml --seed S --reference REF --out RUN
#   jaxiil export --run RUN --moving-average --out RUN/policy.npz
seed: 0                         # PRNG seed: the same seed gives the same run, bit for bit
env:
  name: blind_grasp             # the soft arm and the blind-grasp task (jaxiil/arm)
  config: experiments/configs/arm_sturdy_graze_20s.yaml  # the sturdy objects, the phase at the first contact
  rewards: {contact: 2.0, contact_loss: 0.1, knock_over: 2.0, enclosure: 10.0,  # touching pays (session 5)
            exploration_knock_over: 20.0}  # the reference's search pays for toppling the object
network:
  gru_sizes: [64, 64]           # actor GRU layers (the paper: [256, 256])
  mlp_hidden: [64]              # actor MLP head hidden layers (the paper: [256])
  critic_gru_sizes: [64]        # each critic's own recurrent encoder of the observation history
  critic_mlp_hidden: [64]       # critic head hidden layers on concat(encoding, action)
  activation: relu              # relu | tanh | elu | gelu, for the MLP layers
  prev_action: true             # the input also carries the previous action
  critic_privileged: true       # the critics also see the true state (see the header)
  log_std_min: -5.0             # lower bound of the actor's log standard deviation
  log_std_max: 2.0              # upper bound of the actor's log standard deviation
replay:
  capacity: 8192                # stored sequences (each burn_in + steps_per_iter steps)
  burn_in: 8                    # steps replayed under stop_gradient from the stored state
  start_state: stored           # stored: R2D2 stored recurrent state; zero: windows start at zero
sac:
  gamma: 0.95                   # discount per control step (0.2 s)
  tau: 0.01                     # target-critic Polyak rate per update
  actor_lr: 0.001               # Adam learning rate of the actor
  critic_lr: 0.001              # Adam learning rate of the critics
  alpha_lr: 0.001               # Adam learning rate of log(alpha)
  init_alpha: 0.2               # initial entropy temperature
  batch_size: 32                # sequences per gradient update
  max_grad_norm: 10.0           # global-norm gradient clip (actor and critics)
  target_entropy_scale: 1.0     # target entropy = -scale * act_dim
  reward_scale: 1.0             # rewards are multiplied by this before the Bellman target
  actor_average_decay: 0.9999   # the actor's moving average, per update (see the header)
iil:
  schedule: linear              # linear | cosine | constant: exploration share of phase-0 steps
  start: 1.0                    # share at the first update of the iil stage
  floor: 0.5                    # half the pre-contact steps stay on Eq. 2 (the paper: 0; session 5)
  decay_env_steps: 512000       # env steps of the stage over which the share falls from start to floor
  exploration_weight: 1.0       # lambda_exp of Eq. 1 (reference-guided exploration loss)
  grasp_weight: 0.05            # lambda_grasp of Eq. 1: the actor's mean follows the teachers; Eq. 3 tunes its spread
  grasp_decay: linear           # beyond the paper: then lambda_grasp falls (see the header)
  grasp_decay_start: 1792000    # env steps of the stage: iteration 3500, the long run's peak
  grasp_decay_env_steps: 256000 # 500 iterations
  grasp_final_weight: 0.005     # a tenth of lambda_grasp from iteration 4000 on
  init_from_reference: false    # start the IIP from the reference's weights instead of fresh
guide:                          # beyond the paper: a privileged teacher of the grasp phase (training only)
  policy: finger_touch_arm      # blind two-touch grasp (jaxiil.arm.touch_grasp), 1st estimate from the arm
  envs: 0.25                    # the first quarter of the training envs
  imitation_weight: 5.0         # lambda_imit of the actor's imitation term
  imitate: all                  # DAgger: every step after a contact, the IIP's own too, labelled by the teacher
  approach_steps: 12            # control steps from the contact to the elbow's rise
loop:
  num_envs: 32                  # parallel envs (vmapped)
  steps_per_iter: 16            # control steps per env per iteration (one stored sequence)
  updates_per_iter: 8           # gradient updates per iteration
  warmup_iters: 3               # first iterations act uniformly at random and do not update
  exploration_iters: 500         # iterations of the exploration stage (warm-up included)
  iil_iters: 12000              # iterations of the iil stage: the tenth's 9000 and its plateau beyond
  eval_every: 125               # iterations between deterministic evaluations (0: only at the end)
  eval_envs: 32                 # envs per evaluation
  eval_steps: 115               # control steps per evaluation: one episode (20 s task + 3 s lift test)
  checkpoint_every: 125         # iterations between checkpoints (a kill loses at most this)
  keep_checkpoints: 28          # the newest 3500 iterations' checkpoints
  shard_envs: false             # spread the envs over all devices with jax.sharding
  env_kernel: auto              # auto: the fused CPU kernel where it builds (one device), else xla | xla | native
  progress: false               # no progress bar: the run writes to a log under nohup

# cpu_sturdy_iil_touch_graze_fade.yaml with the grasp (SAC) term falling to a tenth of its weight
# (iil.grasp_final_weight 0.005) instead of to 0, over the same 500 iterations from 3500. Why:
# faded to 0, Eq. 3 no longer trains the actor's spread (its log-std head), so the faded
# actor's entropy drifts from -4 to -6.2 to -7.6 and its training episodes grow less noisy, and
# the temperature stops (docs/results.md, session 27). Does a tenth of the term keep the spread
# and the temperature working and still hold the lift, or is any pull of Eq. 3 what undoes it?
# A long run's checkpoint at or before iteration 3500 branches into it as into the fade config
# (its header).
# Result (docs/results.md, session 28; three seeds branched at 3500 off session 26's long runs,
# as the fade's): the entropy stays at its target (-4) and alpha at 0.9-2.1e-3; over 7501-9000
# 12.1 % of the grid a checkpoint and 14.8 % the mean of 6, against the fade's 8.8 % and 12.7 %
# on the same branches (ahead a checkpoint on two seeds of three, averaged on all three).
# Session 29, two more seeds (branched at 3500 off their fade runs, which are the long run up to
# there) and seeds 1-3 trained on to 12000: over five seeds at 7501-9000, 12.2 % a checkpoint
# and 15.5 % the mean of 6 (the fade: 8.6 % and 14.3 %), 16.1 % averaged on fresh placements
# (the fade: 11.9 %); past 9000 no more (14.5-14.8 % averaged to 12000). From scratch
# (then `jaxiil export --run RUN --average-last 6`):
#   jaxiil train --config experiments/configs/cpu_touch_iil.yaml --seed S --stage exploration --out REF
#   jaxiil train --config experiments/configs/cpu_sturdy_iil_touch_graze_fade_tenth.yaml --seed S --reference REF --out RUN
# Session 30: trained on to 12000 (as _tenth_average.yaml, which also keeps the actor's moving
# average), its moving average lifts 21.0 % of the grid at 12000 over five seeds, the mean of
# its last 24 checkpoints 18.7 %; that config is now the README's best recipe.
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
  iil_iters: 9000               # iterations of the iil stage (warm-up included): past the long runs' fall
  eval_every: 125               # iterations between deterministic evaluations (0: only at the end)
  eval_envs: 32                 # envs per evaluation
  eval_steps: 115               # control steps per evaluation: one episode (20 s task + 3 s lift test)
  checkpoint_every: 125         # iterations between checkpoints (a kill loses at most this)
  keep_checkpoints: 28          # the newest 3500 iterations' checkpoints
  shard_envs: false             # spread the envs over all devices with jax.sharding
  env_kernel: auto              # auto: the fused CPU kernel where it builds (one device), else xla | xla | native
  progress: false               # no progress bar: the run writes to a log under nohup

# cpu_careful_iil.yaml with whole-episode replay windows (session 10): issue 4's other choice of
# how a sampled window starts (the R2D2 stored state with a burn-in, or whole episodes from
# zero). An episode is 55 control steps (40 + the 15 of the lift test); the envs of a run start
# together and run fixed-length episodes, so with steps_per_iter 55 and no burn-in every stored
# sequence is one whole episode, its first step an episode start where the recurrent state is
# zeroed whatever the window's start state (tests/agents/test_replay.py). `start_state` stays
# `stored` for the one exception: a simulation that blows up resets its env early, and that
# env's later windows start mid-episode, where the stored state is the right one and zero not.
# Matched to cpu_careful_iil_w16.yaml (24-step windows, 16 + 8 burn-in): the IIL stage's env
# steps (1018 iterations of 32 x 55 = 1.79 M), its gradient updates (27 an iteration: 27,486
# against 28,000), the trained steps per env step (27 x 10 windows x 55 / 1760 = 8.4 against
# 8), the replay history (2400 episodes = 132 k distinct steps against 131 k) and the
# exploration share's decay (7860 updates = 291 iterations = 512 k env steps, as there).
# Session 10's runs trained the iil stage alone against the reference of cpu_careful_iil.yaml's
# run of the same seed (its folder copied):
#   mkdir -p RUN && cp -r CAREFUL_RUN/exploration RUN/
#   jaxiil train --config experiments/configs/cpu_careful_iil_ep.yaml --seed 2 --stage iil --out RUN
# Run whole, its exploration stage (146 iterations = 257 k env steps, as cpu_careful_iil.yaml's
# 1000 of 256) also learns from whole episodes.
seed: 0                         # PRNG seed: the same seed gives the same run, bit for bit
env:
  name: blind_grasp             # the soft arm and the blind-grasp task (jaxiil/arm)
  config: experiments/configs/arm_graspable.yaml  # n_elem 10, dt 2e-4 s, 8 s episodes, finger routing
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
  capacity: 2400                # stored sequences: whole episodes (burn_in + steps_per_iter = 55 steps)
  burn_in: 0                    # no burn-in: each window starts at its episode's start
  start_state: stored           # = zero at a whole episode's start; right after an early reset
sac:
  gamma: 0.95                   # discount per control step (0.2 s)
  tau: 0.01                     # target-critic Polyak rate per update
  actor_lr: 0.001               # Adam learning rate of the actor
  critic_lr: 0.001              # Adam learning rate of the critics
  alpha_lr: 0.001               # Adam learning rate of log(alpha)
  init_alpha: 0.2               # initial entropy temperature
  batch_size: 10                # whole-episode windows per gradient update (550 trained steps)
  max_grad_norm: 10.0           # global-norm gradient clip (actor and critics)
  target_entropy_scale: 1.0     # target entropy = -scale * act_dim
  reward_scale: 1.0             # rewards are multiplied by this before the Bellman target
iil:
  schedule: linear              # linear | cosine | constant: exploration share of phase-0 steps
  start: 1.0                    # share at the first update of the iil stage
  floor: 0.5                    # half the pre-contact steps stay on Eq. 2 (the paper: 0; session 5)
  decay_updates: 7860           # updates over which the share falls (291 iterations, 512 k env steps)
  exploration_weight: 1.0       # lambda_exp of Eq. 1 (reference-guided exploration loss)
  grasp_weight: 1.0             # lambda_grasp of Eq. 1 (SAC loss)
  init_from_reference: false    # start the IIP from the reference's weights instead of fresh
guide:                          # beyond the paper: a privileged teacher of the grasp phase (training only)
  policy: finger_oracle         # jaxiil.arm.scripted's grasp, from the first contact, in a share of the envs
  envs: 0.25                    # the first quarter of the training envs
  imitation_weight: 5.0         # lambda_imit of the actor's imitation term
  imitate: all                  # DAgger: every step after a contact, the IIP's own too, labelled by the teacher
  approach_steps: 12            # control steps from the contact to the elbow's rise
loop:
  num_envs: 32                  # parallel envs (vmapped)
  steps_per_iter: 55            # control steps per env per iteration: one whole episode
  updates_per_iter: 27          # gradient updates per iteration
  warmup_iters: 3               # first iterations act uniformly at random and do not update
  exploration_iters: 146        # iterations of the exploration stage (warm-up included)
  iil_iters: 1018               # iterations of the iil stage (warm-up included)
  eval_every: 36                # iterations between deterministic evaluations (0: only at the end)
  eval_envs: 32                 # envs per evaluation
  eval_steps: 55                # control steps per evaluation: one episode (8 s task + 3 s lift test)
  checkpoint_every: 36          # iterations between checkpoints (a kill loses at most this)
  keep_checkpoints: 10          # newest checkpoints kept per stage (eval reads them all)
  shard_envs: false             # spread the envs over all devices with jax.sharding
  env_kernel: auto              # auto: the fused CPU kernel where it builds (one device), else xla | xla | native
  progress: false               # no progress bar: the run writes to a log under nohup

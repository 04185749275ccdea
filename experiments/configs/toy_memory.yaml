# Recurrent SAC on the toy memory task: a +1/-1 cue is seen only at the first step, and the
# last step is rewarded by cue * action. Run: jaxiil train --config experiments/configs/toy_memory.yaml
seed: 0                         # PRNG seed: the same seed gives the same run, bit for bit
env:
  name: memory                  # registered env (jaxiil.agents.envs): memory | point_mass | ...
  length: 4                     # control steps per episode; the cue is shown at step 0 only
network:
  gru_sizes: [32]               # actor GRU layers (units each); [] gives a feedforward actor
  mlp_hidden: [32]              # actor MLP head hidden layers on the last GRU state
  critic_gru_sizes: [32]        # each critic's own recurrent encoder of the input history
  critic_mlp_hidden: [32]       # critic head hidden layers on concat(encoding, action)
  activation: relu              # relu | tanh | elu | gelu, for the MLP layers
  prev_action: false            # input = obs only (paper: h_k = f(o_k, h_{k-1})); true adds a_{k-1}
  log_std_min: -5.0             # lower bound of the actor's log standard deviation
  log_std_max: 2.0              # upper bound of the actor's log standard deviation
replay:
  capacity: 1024                # stored sequences (each burn_in + steps_per_iter steps)
  burn_in: 4                    # steps replayed under stop_gradient from the stored state
  start_state: stored           # stored: R2D2 stored recurrent state; zero: start windows at zero
sac:
  gamma: 0.9                    # discount per control step
  tau: 0.01                     # target-critic Polyak rate per update
  actor_lr: 0.001               # Adam learning rate of the actor
  critic_lr: 0.001              # Adam learning rate of the critics
  alpha_lr: 0.001               # Adam learning rate of log(alpha)
  init_alpha: 0.1               # initial entropy temperature
  batch_size: 32                # sequences per gradient update
  max_grad_norm: 10.0           # global-norm gradient clip (actor and critics)
  target_entropy_scale: 1.0     # target entropy = -scale * act_dim
  reward_scale: 1.0             # rewards are multiplied by this before the Bellman target
iil:
  schedule: linear              # linear | cosine | constant: exploration share of phase-0 steps
  start: 1.0                    # share at the first update of the iil stage
  floor: 0.0                    # share after decay_updates updates
  decay_updates: 2000           # updates over which the share falls from start to floor
  decay_env_steps: null         # or: env steps of the stage over which it falls (set one of the two)
  exploration_weight: 1.0       # lambda_exp of Eq. 1 (reference-guided exploration loss)
  grasp_weight: 1.0             # lambda_grasp of Eq. 1 (SAC loss)
  init_from_reference: false    # start the IIP from the reference's weights instead of fresh
loop:
  num_envs: 16                  # parallel envs (vmapped)
  steps_per_iter: 8             # control steps per env per iteration (one stored sequence)
  updates_per_iter: 8           # gradient updates per iteration
  warmup_iters: 4               # first iterations act uniformly at random and do not update
  exploration_iters: 300        # iterations of the exploration stage (warm-up included)
  iil_iters: 300                # iterations of the iil stage (warm-up included)
  eval_every: 50                # iterations between deterministic evaluations (0: only at the end)
  eval_envs: 128                # envs per evaluation
  eval_steps: 8                 # control steps per evaluation (two episodes per env here)
  checkpoint_every: 50          # iterations between checkpoints (a kill loses at most this)
  keep_checkpoints: 3           # newest checkpoints kept per stage
  shard_envs: false             # spread the envs over all devices with jax.sharding
  env_kernel: auto              # auto: the fused CPU kernel where it builds (one device), else xla | xla | native
  progress: true                # show a progress bar

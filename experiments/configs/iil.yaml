# The paper's setting: the reference arm and task, GRU 2 x 256 + MLP 256 actor, twin recurrent
# critics, exploration stage then IIL. Sized for a GPU or a long CPU run.
# Run: jaxiil train --config experiments/configs/iil.yaml
seed: 0                         # PRNG seed: the same seed gives the same run, bit for bit
env:
  name: blind_grasp             # the soft arm and the blind-grasp task (jaxiil/arm)
  config: experiments/configs/arm_default.yaml   # the reference arm: n_elem 20, dt 1e-4, 40 s task
network:
  gru_sizes: [256, 256]         # actor GRU layers (the paper's two layers of 256)
  mlp_hidden: [256]             # actor MLP head: one hidden layer of 256 (the paper)
  critic_gru_sizes: [256]       # each critic's own recurrent encoder of the observation history
  critic_mlp_hidden: [256]      # critic head hidden layers on concat(encoding, action)
  activation: relu              # relu | tanh | elu | gelu, for the MLP layers
  prev_action: false            # input = obs only (paper: h_k = f(o_k, h_{k-1}))
  log_std_min: -5.0             # lower bound of the actor's log standard deviation
  log_std_max: 2.0              # upper bound of the actor's log standard deviation
replay:
  capacity: 65536               # stored sequences (each burn_in + steps_per_iter steps)
  burn_in: 16                   # steps replayed under stop_gradient from the stored state
  start_state: stored           # stored: R2D2 stored recurrent state; zero: windows start at zero
sac:
  gamma: 0.99                   # discount per control step (0.2 s)
  tau: 0.01                     # target-critic Polyak rate per update
  actor_lr: 0.0003              # Adam learning rate of the actor
  critic_lr: 0.0003             # Adam learning rate of the critics
  alpha_lr: 0.0003              # Adam learning rate of log(alpha)
  init_alpha: 0.2               # initial entropy temperature
  batch_size: 256               # sequences per gradient update
  max_grad_norm: 10.0           # global-norm gradient clip (actor and critics)
  target_entropy_scale: 1.0     # target entropy = -scale * act_dim
  reward_scale: 1.0             # rewards are multiplied by this before the Bellman target
iil:
  schedule: linear              # linear | cosine | constant: exploration share of phase-0 steps
  start: 1.0                    # share at the first update of the iil stage
  floor: 0.0                    # share after decay_updates updates
  decay_updates: 200000           # updates over which the share falls from start to floor
  exploration_weight: 1.0       # lambda_exp of Eq. 1 (reference-guided exploration loss)
  grasp_weight: 1.0             # lambda_grasp of Eq. 1 (SAC loss)
  init_from_reference: false    # start the IIP from the reference's weights instead of fresh
loop:
  num_envs: 1024                # parallel envs (vmapped; sharded when shard_envs)
  steps_per_iter: 32            # control steps per env per iteration (one stored sequence)
  updates_per_iter: 32          # gradient updates per iteration
  warmup_iters: 10              # first iterations act uniformly at random and do not update
  exploration_iters: 3000        # iterations of the exploration stage (warm-up included)
  iil_iters: 10000                # iterations of the iil stage (warm-up included)
  eval_every: 100               # iterations between deterministic evaluations (0: only at the end)
  eval_envs: 256                # envs per evaluation
  eval_steps: 215               # control steps per evaluation: one episode (40 s task + 3 s lift test)
  checkpoint_every: 50          # iterations between checkpoints (a kill loses at most this)
  keep_checkpoints: 3           # newest checkpoints kept per stage
  shard_envs: true              # spread the envs over all devices with jax.sharding
  env_kernel: auto              # auto: the fused CPU kernel where it builds (one device), else xla | xla | native
  progress: true                # show a progress bar

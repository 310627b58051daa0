device: cpu
seed: 0
env:
  map_size: 60
  num_agents: 2
  num_targets: 6
  max_steps: 250
  view_radius:
  - 4
  - 5
  start_radius: 3.0
  collision: forbid
  scenario: beta
  shared_map: true
  stale_steps: 100
  beta_spawn: 0.5
  beta_min_explored: 2
  target_exclusion_radius: 5
maps:
  source: ../shared/maps/dungeon_train.npz:0:5413
  largest_region: false
reward:
  explore_scale: 0.1
  explore_weight: 4.0
  collision_weight: 30.0
  repeat_weight: 1.0
  repeat_count: 3
  repeat_window: 10
  repeat_sign: toward
  find_reward: 0.1
  view_weight: 0.03
  view_offset: 1.0
algo:
  name: hct
  clip: 0.2
  gamma: 0.99
  gae_lambda: 0.95
  huber_delta: 10.0
  value_clip: 0.2
  entropy_coef: 0.01
  max_grad_norm: 10.0
  lr: 0.0005
  critic_lr: 0.0005
  adam_eps: 1.0e-05
  ppo_epochs: 5
  num_minibatches: 1
  normalize_advantages: true
  share_actor: false
  sequential: true
  fixed_order: false
  rollout_steps: 16
  value_norm: true
  team_reward: false
  buffer_size: 10000
  replay_half: true
  batch_size: 256
  updates_per_iteration: 16
  learning_starts: 2000
  tau: 0.005
  alpha_lr: 0.0003
  init_alpha: 0.2
  target_entropy_ratio: 0.5
network:
  conv_channels:
  - 8
  - 32
  - 32
  channel_hidden: 64
  token_hidden: 64
  head_hidden: 64
  mixer_blocks: 1
curriculum:
  enabled: true
  e_min: 10
  e_max: 250
  patience: 8
  reset_best_on_step: true
train:
  name: hct_beta
  total_steps: 100000000
  num_envs: 32
  seed: 1
  log_every: 1
  checkpoint_every: 20
  torch_threads: 1
  progress: false
  plot_every: 50
robot:
  profile: turtlebot3_burger
  cell_size_m: 0.25
  step_period_s: 3.5
  control_dt_s: 0.01

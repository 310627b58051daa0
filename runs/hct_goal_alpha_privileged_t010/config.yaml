device: auto
fast_math: true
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
  scenario: alpha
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
  explore_weight: 0.0
  collision_weight: 30.0
  repeat_weight: 1.0
  repeat_count: 3
  repeat_window: 10
  repeat_sign: toward
  find_reward: 1.0
  view_weight: 0.0
  view_offset: 1.0
algo:
  name: hct_goal
  gamma: 0.99
  entropy_coef: 0.0
  max_grad_norm: 10.0
  lr: 0.0005
  critic_lr: 0.0005
  adam_eps: 1.0e-05
  minibatch_size: 512
  micro_batch: 512
  critic_input: team
  critic_privileged: true
  batched_act: auto
  share_actor: false
  rollout_steps: 32
  finish_bonus: 1.0
  ppo:
    clip: 0.2
    gae_lambda: 0.95
    huber_delta: 10.0
    value_clip: 0.2
    epochs: 5
    normalize_advantages: true
    sequential: true
    fixed_order: false
    value_norm: true
    team_reward: false
  imitation:
    teacher: coordinated
    teacher_decay: 20
    teacher_floor: 0.0
    target: path
    epochs: 2
    augment: none
    buffer: 0
    probe_envs: 8
    value_epochs: 2
  sac:
    buffer_size: 10000
    replay_in_checkpoint: true
    replay_half: true
    batch_size: 256
    updates_per_iteration: 16
    learning_starts: 2000
    tau: 0.005
    alpha_lr: 0.0003
    init_alpha: 0.2
    target_entropy_ratio: 0.5
    critic_warmup_steps: 0
  warm_start:
    init_from: ''
    team_size: same
  goal:
    critic_warmup_iterations: 80
    prior_kl_coef: 0.05
    prior_kl_iterations: 500
    imitation_iterations: 0
network:
  conv_channels:
  - 8
  - 32
  - 32
  channel_hidden: 64
  token_hidden: 64
  head_hidden: 64
  mixer_blocks: 1
goal:
  candidates: 8
  separation: 4
  temperature: 0.1
  hidden: 64
  heads: 4
  prior_logits: true
curriculum:
  enabled: false
  e_min: 10
  e_max: 250
  e_start: 0
  patience: 200
  window: 128
  reset_best_on_step: true
train:
  name: hct_goal_alpha_privileged_t010
  total_steps: 20000000
  max_wall_s: 0
  num_envs: 64
  seed: 1
  log_every: 1
  checkpoint_every: 50
  torch_threads: 1
  precision: auto
  tune_allocator: true
  progress: false
  plot_every: 50
  fallback_maps: generated:1024:0
  tensorboard: false
robot:
  profile: turtlebot3_burger
  cell_size_m: 0.25
  step_period_s: 3.5
  control_dt_s: 0.01
  wait_for_leader: true
eval:
  maps: ../shared/maps/dungeon_train.npz:5413:5663
  fallback_maps: generated:250:1
  episodes: 250
  cycle_maps: false
  scenarios:
  - alpha
  - beta
  agents:
  - 2
  max_steps: 250
  seed: 0
  num_envs: 250
  temperature: 1.0
hybrid:
  repeat_count: 3
  window: 10
planner:
  rescue_replan: others
  gain_radius: 4
  stale_weight: 0.0
  distance_cost: 1.0
  stale_distance_cost: 1.0
  hysteresis: 10.0
  rank_cost: 20.0
  avoid_agents: true
  belief_radius: 4
  belief_offset: 4
  belief_unknown_weight: 1.0
  belief_explore: 0.03
  belief_hysteresis: 0.2
  belief_rank_cost: 0.0
  lookahead_k: 4
  lookahead_steps: 16
ros:
  control_hz: 20.0
  reach_tolerance_m: 0.05
  late_wait_s: 3.0
  detections_topic: detections
  known_map_topic: /team/known_map
  step_topic: /team/step
  master_timeout_s: 5.0
  map_timeout_s: 30.0
  odom_timeout_s: 30.0
  startup_timeout_s: 300.0
  command_timeout_s: 10.0
  wheel_ramp: gazebo
  trajectory_hz: 10.0
  torch_threads: 1

# MASAC baseline (§VI-B 3): discrete multi-agent soft actor-critic, twin Q critics over the joint
# action, Polyak-averaged targets, one entropy temperature per agent, replay on the device,
# simultaneous updates; collisions forbidden, no curriculum.
env:
  collision: forbid
  max_steps: 250
algo:
  name: masac
  share_actor: false
  gamma: 0.99
  lr: 3.0e-4
  critic_lr: 3.0e-4
  adam_eps: 1.0e-5
  max_grad_norm: 10.0
  rollout_steps: 8
  sac:
    buffer_size: 10000
    replay_half: true
    batch_size: 256
    updates_per_iteration: 16
    learning_starts: 2000
    tau: 0.005
    alpha_lr: 3.0e-4
    init_alpha: 0.2
    target_entropy_ratio: 0.5
curriculum:
  enabled: false
train:
  name: masac
  num_envs: 64

# HAPPO baseline (§VI-B 1): HCT's update, but collisions are allowed in training (a collision ends
# the episode with the penalty) and there is no curriculum (every episode runs to env.max_steps).
env:
  collision: reset
  max_steps: 250
algo:
  name: happo
  share_actor: false
  gamma: 0.99
  entropy_coef: 0.01
  max_grad_norm: 10.0
  lr: 5.0e-4
  critic_lr: 5.0e-4
  adam_eps: 1.0e-5
  minibatch_size: 0
  rollout_steps: 32
  ppo:
    sequential: true
    fixed_order: false
    clip: 0.2
    gae_lambda: 0.95
    huber_delta: 10.0
    value_clip: 0.2
    value_norm: true
    epochs: 5
    normalize_advantages: true
    team_reward: false
curriculum:
  enabled: false
train:
  name: happo
  num_envs: 64

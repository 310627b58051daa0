# HCT (paper §IV-B): HAPPO-style sequential updates, one actor per agent, collisions forbidden,
# step-limit curriculum (eqs. 3-4). Hyperparameters in the manner of the reference HAPPO (HARL).
env:
  collision: forbid       # blocked agents stay; the episode goes on
  max_steps: 250
algo:
  name: hct
  share_actor: false      # one actor per agent (no parameter sharing)
  gamma: 0.99
  entropy_coef: 0.01
  max_grad_norm: 10.0
  lr: 5.0e-4
  critic_lr: 5.0e-4
  adam_eps: 1.0e-5
  minibatch_size: 0       # one gradient step per epoch over the whole rollout (HARL's), in micro-batches of 512
  critic_input: team      # one V(s) per environment on the team reward; faster per step than `agent` (docs/performance.md)
  rollout_steps: 32
  ppo:
    sequential: true        # agents update one after another, weighted by the eq. 10 factor
    fixed_order: false      # a fresh random agent order every iteration
    clip: 0.2
    gae_lambda: 0.95
    huber_delta: 10.0
    value_clip: 0.2
    value_norm: true
    epochs: 5
    normalize_advantages: true
    team_reward: false
curriculum:
  enabled: true
  e_min: 10
  e_max: 250
  patience: 200
  reset_best_on_step: true
train:
  name: hct
  num_envs: 64

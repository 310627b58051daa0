# HCT at the goal level (docs/goal-policy.md): every step each agent chooses one of goal.candidates
# candidate goals, scored by the `belief` planner's utility over a temperature plus a learned correction
# that starts at zero, so training starts from the planner; one actor per agent, HCT's sequential update,
# the team critic. Not the paper's design: the paper's HCT chooses moves (configs/hct.yaml).
env:
  collision: forbid       # blocked agents stay; the episode goes on
  max_steps: 250
algo:
  name: hct_goal
  share_actor: false      # one actor per agent
  gamma: 0.99
  entropy_coef: 0.0       # the temperature of the prior already spreads the choices; a bonus would push them to uniform over candidates
  max_grad_norm: 10.0
  lr: 5.0e-4
  critic_lr: 5.0e-4
  adam_eps: 1.0e-5
  minibatch_size: 512     # 4 gradient steps per epoch over the 2,048-sample rollout: the zero-initialised correction moves within a session
  critic_input: team      # V(s) of the team state on the team reward (a centralised critic)
  rollout_steps: 32
  finish_bonus: 1.0       # as the shipped hct: finding the last target early pays (docs/departures.md)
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
  goal:
    critic_warmup_iterations: 10
    prior_kl_coef: 0.05
    prior_kl_iterations: 500
curriculum:
  enabled: false          # the untrained policy already finishes most episodes: it trains on the full 250 steps
train:
  name: hct_goal
  num_envs: 64

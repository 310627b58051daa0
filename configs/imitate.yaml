# Planner-guided warm start (DAgger; hmasar_ti/algorithms/imitate.py): one actor shared by the agents
# learns to act like the `coordinated` planner on the states the learner itself reaches, the critic
# fits the returns of those states. `algo.warm_start.init_from: runs/<name>/last.pt` then starts HCT from it.
# Full 250-step episodes (no curriculum): the teacher's behaviour is that of the whole episode.
env:
  collision: forbid
  max_steps: 250
algo:
  name: imitate
  share_actor: true        # one actor on every agent's samples (twice the data per actor); init_from copies it into each HCT actor
  minibatch_size: 512
  critic_input: team       # the critic that configs/hct.yaml uses, so init_from can hand it over
  entropy_coef: 0.005      # small: keeps the policy stochastic without fighting the labels
  lr: 1.0e-3
  critic_lr: 5.0e-4
  max_grad_norm: 10.0
  gamma: 0.99
  rollout_steps: 32
  ppo:
    gae_lambda: 0.95
    value_norm: true
  imitation:
    teacher: coordinated
    teacher_decay: 100       # iterations (of 64 envs x 32 steps) over which the teacher's share of the acting falls from 1 ...
    teacher_floor: 0.0       # ... to 0: from then on plain DAgger, the learner acts and the teacher labels
    target: path   # every move on a shortest path to the teacher's goal (the alternative is `action`, the teacher's one move)
    epochs: 4      # 32 gradient steps of 512 samples per iteration, drawn from the buffer
    buffer: 65536  # environment steps of labelled states (x 2 agents x 3,600 bytes = 472 MB at 60x60)
    probe_envs: 8            # learner-alone environments: the learner-alone success rate and the accuracy on its own states
    value_epochs: 2
planner:
  hysteresis: 0.0          # the teacher without its memory of the previous goal: its choice is then a function of
                           # what the observation shows (measured on maps 5000-5249, seed 1: alpha SR 100 / ASC 74.6,
                           # beta 98.8 / 135.2, as with the default 10.0), so the labels are ones the network can read
curriculum:
  enabled: false
train:
  name: imitate
  num_envs: 64
  total_steps: 2000000

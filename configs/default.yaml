# Every key of hmasar_ti with its default. Other YAML files in configs/ and
# `dotted.key=value` overrides may only change keys that exist here.

device: auto              # auto | cpu | cuda | vulkan | metal (macOS): where Taichi kernels run; torch tensors too, except vulkan/metal (CPU). auto: cuda or cpu; a missing device is an error
fast_math: true           # Taichi's fast math: the CPU backend may reorder float sums (faster). false: float results equal bit for bit across backends (CPU, Vulkan); true moves the view reward's last bit on the CPU
seed: 0                   # base seed of the counter-based random generator (docs/rules.md §World, Randomness)

env:
  map_size: 60            # H = W of the grid; smaller maps are padded with walls (kernel limit 256)
  num_agents: 2           # N robots in the team (1..8)
  num_targets: 6          # K moving targets (1..32)
  max_steps: 250          # episode truncation step (the curriculum overrides it in training)
  view_radius: [4, 5]     # each agent draws its view radius uniformly from this list each step; an int fixes it
  start_radius: 3.0       # agents start within this Euclidean distance of the start centre (grows by 1 if too few cells)
  collision: forbid       # forbid: blocked agents stay | reset: any collision ends the episode (HAPPO baseline)
  scenario: alpha         # alpha: targets from the start | beta: targets appear once beta_spawn of the map is known
  shared_map: true        # the team shares one known map (the only mode implemented)
  stale_steps: 100        # tau = 0.3 * min(1, (now - last_seen) / stale_steps)
  beta_spawn: 0.5         # beta: share of the map's free cells that must be known before targets appear
  beta_min_explored: 2    # beta: targets placed on known (explored) free cells at spawn
  target_exclusion_radius: 5  # alpha: targets start on cells not visible at this radius from any agent start

maps:
  source: "generated:512:0"   # npz file (optionally FILE.npz:START:STOP), PNG folder, ROS .yaml or generated:COUNT:SEED
  largest_region: false   # true: keep the largest 4-connected free region of a map instead of rejecting it

reward:
  explore_scale: 0.1      # eq. 1 outer factor of r_e
  explore_weight: 4.0     # eq. 1 weight of m_ex (newly known free cells in this agent's view)
  collision_weight: 30.0  # eq. 1 weight of i_c
  repeat_weight: 1.0      # eq. 1 weight of i_rep
  repeat_count: 3         # i_rep applies when the cell occurs this many times ...
  repeat_window: 10       # ... among the agent's last this-many positions
  repeat_sign: toward     # toward: +1 when the move shortens the path to the stalest cell | literal: the paper's text (+1 when p_t < p_t+1)
  find_reward: 0.1        # eq. 2 reward per target found by this agent this step
  view_weight: 0.03       # eq. 2 weight of sum(1 - tau_i / 0.3) over visible free cells
  view_offset: 1.0        # eq. 2 constant subtracted when no target is found

algo:
  name: hct               # training algorithm, a name registered in hmasar_ti.algorithms.ALGORITHMS
  gamma: 0.99             # discount factor of the returns and of GAE
  entropy_coef: 0.01      # weight of the policy entropy bonus subtracted from the actor loss
  max_grad_norm: 10.0     # global gradient-norm clip of each actor and the critic
  lr: 5.0e-4              # Adam learning rate of the actors
  critic_lr: 5.0e-4       # Adam learning rate of the critic
  adam_eps: 1.0e-5        # Adam epsilon
  minibatch_size: 0       # samples per gradient step (the rollout is split into minibatches of this size, the tail smaller); 0 = the whole rollout at once. 0: with 512, HCT took 4x the steps per epoch, approx-KL rose to 0.09 and the policy's entropy collapsed within 20 minutes
  micro_batch: 512        # samples per forward/backward pass: a minibatch's gradient is accumulated over chunks of this size (same maths, activations in cache), and every no-grad pass runs in such chunks; 0 = the whole minibatch. 512: fastest per sample in bf16 on the 2-core dev box
  critic_input: agent     # agent: V(o_i) per agent from its own map, on its own reward | team: one V(s) per environment over the team map + time-used plane, on the team reward (HARL's EP state; truncations become terminations, since time is in the state)
  critic_privileged: false  # not in the paper; team critic only: two more planes of training-time state the actors never see, the number of active targets in each cell and the whole map's walls (an asymmetric, centralised critic: the value need not guess where the targets are)
  batched_act: auto       # stacked: the N actors act in one grouped pass (network.stacked_logits) | loop: N calls | auto: stacked on CUDA, loop on the CPU, where the grouped pass measured slower
  share_actor: false      # true: one actor for all agents (MAPPO-style) | false: one per agent (HAPPO/HCT)
  rollout_steps: 32       # environment steps per environment collected per iteration
  finish_bonus: 0.0       # not in the paper: a success at step t adds finish_bonus x (env.max_steps - t) to every agent's training reward (no less than the exploration reward a finished episode forgoes; docs/departures.md); 0 = the reward alone
  ppo:                    # the PPO family's update (happo, hct, happo_nc, mappo, hct_goal; imitate's critic)
    clip: 0.2             # eq. 9 epsilon: the policy ratio is clipped to [1 - clip, 1 + clip]
    gae_lambda: 0.95      # GAE lambda (trace decay of the advantage estimate)
    huber_delta: 10.0     # eq. 12 delta: the value loss is quadratic inside [-delta, delta], linear outside
    value_clip: 0.2       # eq. 11 c: the new value may move at most this far from the rollout's value
    epochs: 5             # passes over the rollout per agent update
    normalize_advantages: true  # normalise A_pi over the rollout before eq. 10
    sequential: true      # true: agents update one after another with the eq. 10 factor | false: all at once, factor 1
    fixed_order: false    # false: a fresh random agent order for the sequential update every iteration (HAPPO)
    value_norm: true      # the critic learns normalised returns (running mean/std, HARL's ValueNorm); value_clip acts in that scale
    team_reward: false    # false: agent i's advantage comes from its own reward r_i | true: every agent uses the team mean reward
  imitation:              # the DAgger warm start (imitate, hmasar_ti/algorithms/imitate.py)
    teacher: coordinated  # the planner imitated (any registered planner name)
    teacher_decay: 20     # iterations over which the teacher's share of the acting decays linearly from 1 to teacher_floor
    teacher_floor: 0.0    # the teacher's share once the decay is over
    target: path          # path: -log of the probability mass on every move that starts a shortest path to the teacher's goal | action: cross-entropy on the teacher's one action
    epochs: 2             # gradient steps per iteration = epochs x rollout samples / minibatch_size, drawn from the buffer
    augment: none         # not in the paper (nor is the warm start): d4 = each sampled state and its target moves under one of the grid's 8 rotations / mirrors, drawn per sample (docs/departures.md) | none = the stored state
    buffer: 0             # ring buffer of labelled states, in environment steps (uint8-coded: 3,600 bytes per agent at 60x60); 0 = the rollout alone
    probe_envs: 8         # environments (the first ones) in which the learner always acts alone: their episodes give the learner-alone success rate (over the last 32 iterations)
    value_epochs: 2       # passes over each rollout of the critic's value loss (imitate); the PPO family uses algo.ppo.epochs
  sac:                    # discrete multi-agent soft actor-critic (masac)
    buffer_size: 10000    # replay capacity in environment steps (each holds N agents' transitions), kept on the simulator's device
    replay_in_checkpoint: true  # false: last.pt leaves the replay out (MBs instead of hundreds of MBs: a resume state that can be committed); a resumed run refills it to learning_starts before its next gradient step
    replay_half: true     # store replayed observations as float16 (halves memory; tau loses ~1e-4) | false: float32
    batch_size: 256       # transitions per gradient step
    updates_per_iteration: 16  # gradient steps after each rollout of rollout_steps x num_envs environment steps
    learning_starts: 2000 # environment steps collected before the first gradient step
    tau: 0.005            # Polyak averaging weight of the target critics
    alpha_lr: 3.0e-4      # Adam learning rate of each agent's entropy temperature
    init_alpha: 0.2       # initial entropy temperature
    target_entropy_ratio: 0.5  # target entropy = ratio * log(4) nats per agent
    critic_warmup_steps: 0  # MASAC: gradient steps of the critics alone before the first actor step (a warm-started run, algo.warm_start.init_from, sets it so the actor is not moved by an unfitted Q)
  warm_start:             # a run that starts from another run's actors and critic (the PPO family, masac)
    init_from: ""         # warm start: a checkpoint (train or model) whose actors (one may initialise all N) and critic start this run; optimisers fresh; "" = random init
    team_size: same       # same: init_from must have been trained for env.num_agents agents | any: a checkpoint with one shared actor (imitate's) may start another team size (the observation and the team critic's input do not depend on it)
  goal:                   # the goal-level policy's update (hct_goal; its candidates and network: goal: below)
    critic_warmup_iterations: 10  # iterations in which the critic alone learns before the actors move (the untrained actors are the planner; an unfitted critic's advantages would only push them off it)
    prior_kl_coef: 0.05   # weight of KL(pi || the planner's distribution) in the actors' loss, decaying linearly to 0 over prior_kl_iterations
    prior_kl_iterations: 500  # iterations over which prior_kl_coef decays to 0 (0 = no decay)
    imitation_iterations: 0  # the first this-many iterations the actors imitate the planner's goal choice (DAgger) instead of HCT's update: the warm start of goal.prior_logits false
network:
  conv_channels: [8, 32, 32]  # output channels of the 3x3 (stride 1), 2x2 (stride 2) and 5x5 (stride 5) convolutions (Fig. 4)
  channel_hidden: 64      # hidden width of the channel block's MLP (over the 6x6 = 36 positions of each channel)
  token_hidden: 64        # hidden width of the token block's MLP (over the channels of each position)
  head_hidden: 64         # width of the fully connected layer between the mixer and the actor/critic head
  mixer_blocks: 1         # number of (channel block, token block) pairs

goal:                     # the goal-level policy hct_goal (hmasar_ti/policies/goal.py): each agent picks one of C candidate goals
  candidates: 8           # C: candidate goals per decision (1..16); slot 0 is the goal the belief planner would take
  separation: 4           # the candidates after slot 0 lie more than this many cells (Chebyshev) from every earlier one: distinct places, not one peak's neighbours
  temperature: 0.25       # the prior logit is ln(utility) / this: the untrained policy draws goals with probability proportional to utility^(1/T), its arg-max is the planner's goal
  hidden: 64              # width of the candidate embedding and of the attention layer over the candidates
  heads: 4                # attention heads
  prior_logits: true      # false: the logits are the network's alone, without the planner's utility (the ablation; the utility stays an input feature)

curriculum:
  enabled: true           # false: no curriculum, every episode runs to env.max_steps (baselines)
  e_min: 10               # eqs. 3-4 E_min: the first E and the step by which E grows
  e_max: 250              # eqs. 3-4 E_max: the largest E
  e_start: 0              # the first E (0 = e_min, the paper's); a warm-started run (algo.warm_start.init_from) may start further on
  patience: 200           # eq. 3 / §VI: E steps up after this many counted iterations without a new best R (the paper's 200 epochs)
  window: 128             # R of eqs. 3-4 is the mean return of the last this-many finished episodes of the current stage; an iteration counts toward patience only once the window is full
  reset_best_on_step: true  # forget the best reward when E steps up (longer episodes change its scale)

train:
  name: hct               # run folder runs/<name>/
  total_steps: 20000000   # environment steps (summed over environments) after which training stops
  max_wall_s: 0           # also stop once the run has trained this many seconds (its wall_s, summed over sessions); 0 = no limit
  num_envs: 64            # environments simulated in parallel during training
  seed: 1                 # seed of the training run (environments, network initialisation, sampling)
  log_every: 1            # iterations between rows of metrics.csv
  checkpoint_every: 50    # iterations between checkpoints in the run folder
  torch_threads: 0        # torch intra-op threads (0 = torch's default)
  precision: auto         # auto | bf16 | fp32: autocast of the networks' forward passes (auto = bf16 where the CPU has AMX/AVX512-BF16 or the GPU supports bf16; masac: fp32 always, bf16 refused)
  tune_allocator: true    # keep freed activation memory in glibc's heap (mallopt), avoiding page faults on every minibatch (Linux CPU only)
  progress: true          # tqdm progress bar on stderr
  plot_every: 50          # iterations between redraws of the learning-curve PNG (also at every checkpoint and the end)
  fallback_maps: "generated:1024:0"  # trained on instead (with a notice) when maps.source names a file that is absent; "" = error
  tensorboard: false      # true: also write every metrics.csv row as TensorBoard scalars to runs/<name>/tb/ (tensorboard is in the marl extra)

robot:
  profile: turtlebot3_burger  # robot-level check: a profile name in configs/robots/ (turtlebot3_burger, turtlebot3_waffle_pi) or a path to a profile YAML
  cell_size_m: 0.25       # side of one grid cell in metres (a 60x60 map is 15 m x 15 m)
  step_period_s: 3.5      # seconds per env step: 3.5 s is the shortest half second that fits the slowest step (180 deg turn + one 0.25 m cell) of both profiles (Burger 3.23 s, Waffle Pi 3.37 s)
  control_dt_s: 0.01      # control period of the base controller in the Euler replay (100 Hz; the slowest step must fit 4096 periods)
  wait_for_leader: true   # timed plans (export, physics replay, bags, live team): a robot entering the cell a teammate leaves in the same step starts its drive when the teammate's starts, so the two bodies do not meet; false = every robot starts at the step's start

eval:                     # evaluate.py (docs/rules.md §Metrics, §Interfaces); the evaluation always runs env.collision: forbid
  maps: "../shared/maps/dungeon_train.npz:5413:5663"  # any load_maps source; a relative path as given where it exists, else from the repo root
  fallback_maps: "generated:250:1"  # used (with a notice) when the shipped default eval.maps names a file that is absent (an eval.maps you set that is absent is an error); "" = error instead
  episodes: 250           # episode i runs on map i of the set (must not exceed the set unless cycle_maps)
  cycle_maps: false       # true: more episodes than maps cycle through the set (episode i on map i mod M)
  scenarios: [alpha, beta]  # env.scenario values to evaluate, each a table
  agents: [2]             # team sizes to evaluate (a list such as [2, 3, 4, 5] also plots SR/ASC against it)
  max_steps: 250          # env.max_steps of every evaluated episode
  seed: 0                 # seed of the evaluated episodes (episode i's randomness comes from (seed, i))
  num_envs: 250           # environments simulated at once (results do not depend on it)
  temperature: 1.0        # learned policies draw actions from softmax(logits / temperature): 1 = the trained policy's own distribution (the paper), 0 = arg-max; planners ignore it

hybrid:                   # the hybrid decision mechanism (docs/rules.md §Planners), around learned policies by default
  repeat_count: 3         # an agent whose cell occurs this many times ...
  window: 10              # ... among its last this-many positions hands over to the rescue algorithm

planner:                  # the classical planners of hmasar_ti/policies/
  rescue_replan: others   # rescue: others = re-plan when another agent's view makes the goal known / refreshes it (docs/rules.md §Planners) | any = any view, the agent's own too
  gain_radius: 4          # coordinated: Chebyshev radius of the window whose value is a goal's information gain
  stale_weight: 0.0       # coordinated: value of a fully stale known free cell relative to an unknown frontier-side cell while frontiers remain (0 = frontiers first; 1 once no frontier is left)
  distance_cost: 1.0      # coordinated: utility lost per step of path length, in unknown-cell units
  stale_distance_cost: 1.0  # coordinated: the same once no frontier is left (re-search of stale cells)
  hysteresis: 10.0        # coordinated: utility bonus of an agent's previous goal (against dithering), in unknown-cell units
  rank_cost: 20.0         # coordinated: utility lost per teammate that is nearer (by path) to the goal (MinPos-style split), in unknown-cell units
  avoid_agents: true      # coordinated: plan around cells that teammates stand on
  belief_radius: 4        # belief: Chebyshev radius of the window whose belief mass a goal cell is worth (what an agent there sees)
  belief_offset: 4        # belief: utility = gain / (path length + this many steps), so a goal next to the agent is not worth infinitely much
  belief_unknown_weight: 1.0  # belief: weight of the belief mass on unknown cells in a frontier goal's window (the area behind the frontier)
  belief_explore: 0.03    # belief: expected targets credited per unknown frontier-side cell in a frontier goal's window (drives exploration while no target exists)
  belief_hysteresis: 0.2  # belief: utility factor 1 + this for an agent's previous goal (against dithering)
  belief_rank_cost: 0.0   # belief: utility factor lost per teammate nearer (by path) to the goal (MinPos-style split)
  lookahead_k: 4          # belief_lookahead: goals of largest utility per agent that the rollout re-scores (1..8; 1 = belief)
  lookahead_steps: 16     # belief_lookahead: steps of the rollout along each candidate's path (0 = belief)

ros:                      # the live ROS team and its MuJoCo simulator node (python -m hmasar_ti.ros, docs/ros-team.md)
  control_hz: 20.0        # odometry samples and velocity commands per simulated second; the simulator node steps in lockstep with the team's commands
  reach_tolerance_m: 0.05 # a robot has reached its next cell when its base is this close to the cell's centre
  late_wait_s: 3.0        # the late-robot rule: when a decision period (robot.step_period_s) ends with a robot short of its cell, the team waits up to this many simulated seconds, then snaps it to the cell it stands on
  detections_topic: detections  # /<robot>/<this>: geometry_msgs/PoseArray of the targets that robot found (map frame)
  known_map_topic: /team/known_map  # the team's known map, nav_msgs/OccupancyGrid (-1 unknown, 0 free, 100 wall), at every decision
  step_topic: /team/step  # std_msgs/UInt32: the team's decision count, at every decision
  master_timeout_s: 5.0   # wall seconds to reach the ROS master of ROS_MASTER_URI before the error
  map_timeout_s: 30.0     # wall seconds the team waits for /map before the error (it logs the wait every 5 s)
  odom_timeout_s: 30.0    # wall seconds the team waits for every robot's first odometry before the error naming the silent ones
  startup_timeout_s: 300.0  # wall seconds the simulator node waits for the team's first velocity commands (loading a policy and compiling its kernels takes a while)
  command_timeout_s: 10.0 # wall seconds a control tick of the simulator waits for every robot's command: a robot that misses it keeps its last one (logged); none answering ends the run with an error
  wheel_ramp: gazebo      # the simulator's wheel ramp (physics/tracker.py): gazebo = the TurtleBot3 Gazebo plugin (1 m/s^2 at 30 Hz) | profile | none
  trajectory_hz: 10.0     # samples per simulated second of each robot's trajectory in the closed-loop result
  torch_threads: 1        # torch threads of the team node (a learned policy's forward pass); 0 = torch's default

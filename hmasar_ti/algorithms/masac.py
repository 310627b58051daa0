"""MASAC [26] baseline: discrete multi-agent soft actor-critic with centralised twin Q critics.

- Actors: one per agent (algo.share_actor: false) or one shared, pi_i(a | o_i) over the 4 moves.
- Critics: twin Q networks Q_k(o_i, a_{-i}) -> 4 values, one per own action a_i, so Q_k(o_i, a_i, a_{-i})
  is a value of the joint action; o_i is agent i's map, which already holds the whole team's
  knowledge and every agent's position (docs/rules.md §Observation). The critics are shared by the agents.
- Target critics, Polyak-averaged with algo.sac.tau after every gradient step.
- One entropy temperature alpha_i per agent, tuned towards target_entropy_ratio * log 4.
- Replay buffer on the simulator's device; every iteration the trainer's rollout is appended and
  algo.sac.updates_per_iteration gradient steps follow, all agents at once.
- algo.sac.replay_in_checkpoint: false leaves the buffer out of last.pt (a few MB instead of hundreds, so a
  long run's resume state can be committed); a resumed run then refills it to algo.sac.learning_starts
  transitions before its next gradient step.
- fp32 throughout: `train.precision: auto` means fp32 here (no bf16 autocast path), and bf16 is refused.
- Warm start (algo.warm_start.init_from, the imitation actor): the actors start from it, the critics fresh, and the
  first algo.sac.critic_warmup_steps gradient steps move the critics only, so that the first policy step
  follows a fitted Q instead of a random one.

One gradient step, with b transitions (o, a, r, o', d) from the buffer (d = terminated, not truncated):
    a' ~ pi(. | o')  (every agent, current policies)
    y_i  = r_i + gamma (1 - d) sum_a' pi_i(a'|o'_i) [min_k Qtarg_k(o'_i, a', a'_{-i}) - alpha_i log pi_i(a'|o'_i)]
    L_Q  = sum_k mean (Q_k(o_i, a_i, a_{-i}) - y_i)^2
    L_pi = mean sum_a pi_i(a|o_i) [alpha_i log pi_i(a|o_i) - min_k Q_k(o_i, a, a_{-i})]
    L_alpha = mean log alpha_i * (H(pi_i(.|o_i)) - target_entropy)        (detached entropy)
"""
from __future__ import annotations

import copy
import math

import torch
import torch.nn as nn
import torch.nn.functional as F

from ..network import NUM_ACTIONS, Actor, MixerTrunk, layer_init, sample_categorical
from .registry import load_actors, register
from .rollout import Rollout


class QCritic(nn.Module):
    """Q(o_i, ., a_{-i}): the Mixer trunk on agent i's map, then the others' one-hot actions -> 4 Q values."""

    def __init__(self, cfg):
        super().__init__()
        self.trunk = MixerTrunk(**MixerTrunk.kwargs_from_config(cfg["network"], cfg["env"]["map_size"]))
        others = (cfg["env"]["num_agents"] - 1) * NUM_ACTIONS
        hidden = cfg["network"]["head_hidden"]
        self.head = nn.Sequential(layer_init(nn.Linear(self.trunk.out_dim + others, hidden)), nn.ReLU(),
                                  layer_init(nn.Linear(hidden, NUM_ACTIONS), std=1.0))

    def forward(self, obs: torch.Tensor, others: torch.Tensor) -> torch.Tensor:
        # obs (B, S, S), others (B, (N-1)*4) one-hot -> (B, 4)
        return self.head(torch.cat([self.trunk(obs), others], -1))


class Replay:
    """Ring buffer of environment steps on the device; observations as float16 when `half`."""

    def __init__(self, capacity: int, num_agents: int, map_size: int, device, half: bool):
        C, N, S = capacity, num_agents, map_size
        odt = torch.float16 if half else torch.float32
        self.obs = torch.zeros((C, N, S, S), dtype=odt, device=device)        # o
        self.next_obs = torch.zeros((C, N, S, S), dtype=odt, device=device)   # o'
        self.actions = torch.zeros((C, N), dtype=torch.int64, device=device)  # a
        self.rewards = torch.zeros((C, N), dtype=torch.float32, device=device)  # r
        self.terminal = torch.zeros(C, dtype=torch.float32, device=device)    # 1 where o' ended the episode by success
        self.capacity, self.ptr, self.size = C, 0, 0

    def add(self, obs, actions, rewards, next_obs, terminal) -> None:
        n = obs.shape[0]
        if n > self.capacity:  # only the newest fit
            obs, actions, rewards, next_obs, terminal = (x[-self.capacity:] for x in
                                                         (obs, actions, rewards, next_obs, terminal))
            n = self.capacity
        idx = (self.ptr + torch.arange(n, device=self.obs.device)) % self.capacity
        self.obs[idx] = obs.to(self.obs.dtype)
        self.next_obs[idx] = next_obs.to(self.obs.dtype)
        self.actions[idx] = actions
        self.rewards[idx] = rewards
        self.terminal[idx] = terminal.float()
        self.ptr = (self.ptr + n) % self.capacity
        self.size = min(self.size + n, self.capacity)

    def sample(self, b: int, generator: torch.Generator):
        i = torch.randint(0, self.size, (b,), generator=generator, device=self.obs.device)
        return (self.obs[i].float(), self.actions[i], self.rewards[i], self.next_obs[i].float(), self.terminal[i])

    def state_dict(self) -> dict:
        return {"obs": self.obs, "next_obs": self.next_obs, "actions": self.actions, "rewards": self.rewards,
                "terminal": self.terminal, "ptr": self.ptr, "size": self.size}

    def load_state_dict(self, s: dict) -> None:
        for k in ("obs", "next_obs", "actions", "rewards", "terminal"):
            getattr(self, k).copy_(s[k])
        self.ptr, self.size = int(s["ptr"]), int(s["size"])


@register("masac")
class MASAC:
    def __init__(self, cfg, device: torch.device, generator: torch.Generator):
        a = cfg.algo
        if cfg.train.precision == "bf16":
            raise ValueError("train.precision=bf16: masac has no bf16 path (its actors and critics run in fp32); "
                             "set train.precision to auto or fp32")
        self.precision = "fp32"        # what train.precision: auto means here, on any hardware
        self.cfg, self.device, self.gen = cfg, device, generator
        self.num_agents = N = cfg.env.num_agents
        self.shared_actor = bool(a.share_actor)
        if a.critic_privileged:
            raise ValueError("algo.critic_privileged: true is for the PPO family's team critic; masac's Q critics "
                             "read the agents' maps (set algo.critic_privileged: false)")
        self.actors = nn.ModuleList(Actor.from_config(cfg) for _ in range(1 if self.shared_actor else N)).to(device)
        self.q1, self.q2 = QCritic(cfg).to(device), QCritic(cfg).to(device)
        self.q1_targ, self.q2_targ = copy.deepcopy(self.q1), copy.deepcopy(self.q2)
        for p in [*self.q1_targ.parameters(), *self.q2_targ.parameters()]:
            p.requires_grad_(False)
        self.log_alpha = torch.full((N,), math.log(a.sac.init_alpha), device=device, requires_grad=True)  # (N,)
        self.target_entropy = a.sac.target_entropy_ratio * math.log(NUM_ACTIONS)
        self.actor_opts = [torch.optim.Adam(actor.parameters(), lr=a.lr, eps=a.adam_eps) for actor in self.actors]
        self.q_opt = torch.optim.Adam([*self.q1.parameters(), *self.q2.parameters()], lr=a.critic_lr, eps=a.adam_eps)
        self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=a.sac.alpha_lr, eps=a.adam_eps)
        self.replay = Replay(a.sac.buffer_size, N, cfg.env.map_size, device, a.sac.replay_half)
        # others[i] = the agent indices except i, (N, N-1)
        self.others = torch.tensor([[j for j in range(N) if j != i] for i in range(N)], dtype=torch.long,
                                   device=device).view(N, N - 1)
        self.env_steps = 0
        self.critic_steps = 0   # gradient steps taken; the first algo.sac.critic_warmup_steps move the critics only

    def warm_start(self, state: dict, source: str) -> None:
        """`algo.warm_start.init_from`: the actors from another run (one shared actor, imitate's, may initialise all N);
        the critics, targets and temperatures stay fresh (an on-policy V cannot start a Q), so they are fitted
        alone for algo.sac.critic_warmup_steps gradient steps before the first actor step moves the warm start."""
        load_actors(self.actors, state["actors"], source)

    # ------------------------------------------------------------------ acting
    def _logits(self, obs: torch.Tensor) -> torch.Tensor:
        """obs (B, N, S, S) -> logits (B, N, 4) of every agent's policy."""
        B, N = obs.shape[:2]
        if self.shared_actor:
            return self.actors[0](obs.flatten(0, 1)).view(B, N, NUM_ACTIONS)
        return torch.stack([self.actors[i](obs[:, i]) for i in range(N)], 1)

    @torch.no_grad()
    def act(self, obs: torch.Tensor, time_frac: torch.Tensor | None = None, t: int | None = None,
            privileged: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """obs (E, N, S, S) -> actions (E, N), log-probs (E, N), zeros (E, N) (no state values)."""
        logp_all = F.log_softmax(self._logits(obs), -1)                                  # (E, N, 4)
        E, N = logp_all.shape[:2]
        actions = sample_categorical(logp_all.exp(), self.gen)                          # (E, N)
        logp = logp_all.gather(-1, actions.unsqueeze(-1)).squeeze(-1)                    # (E, N)
        return actions, logp, torch.zeros_like(logp)

    def _q(self, nets, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """min over `nets` of Q(o_i, ., a_{-i}) for every agent: obs (B, N, S, S), actions (B, N) -> (B, N, 4)."""
        B, N = actions.shape
        onehot = F.one_hot(actions, NUM_ACTIONS).float()                                 # (B, N, 4)
        others = onehot[:, self.others].reshape(B * N, (N - 1) * NUM_ACTIONS)            # (B*N, (N-1)*4)
        flat = obs.flatten(0, 1)                                                         # (B*N, S, S)
        qs = [net(flat, others).view(B, N, NUM_ACTIONS) for net in nets]
        return qs[0] if len(qs) == 1 else torch.min(qs[0], qs[1])

    # ------------------------------------------------------------------ update
    def update(self, buf: Rollout) -> dict[str, float]:
        a = self.cfg.algo
        T, E, N = buf.shape
        S = buf.obs.shape[-1]
        terminal = buf.dones & ~buf.truncated                                             # (T, E) no bootstrap
        self.replay.add(buf.obs.view(T * E, N, S, S), buf.actions.view(T * E, N), buf.rewards.view(T * E, N),
                        buf.next_observations().view(T * E, N, S, S), terminal.view(T * E))
        self.env_steps += T * E
        # the size test matters after a resume from a state without its replay (algo.sac.replay_in_checkpoint:
        # false): the buffer refills before the updates go on; in a fresh run size = env_steps up to capacity
        if (self.env_steps < a.sac.learning_starts
                or self.replay.size < min(a.sac.learning_starts, self.replay.capacity)
                or a.sac.updates_per_iteration == 0):
            return {}
        sums: dict[str, float] = {}
        for _ in range(a.sac.updates_per_iteration):
            for k, v in self._gradient_step().items():
                sums[k] = sums.get(k, 0.0) + v / a.sac.updates_per_iteration
        return sums

    def _gradient_step(self) -> dict[str, float]:
        a = self.cfg.algo
        obs, actions, rewards, next_obs, terminal = self.replay.sample(a.sac.batch_size, self.gen)
        alpha = self.log_alpha.exp().detach()                                            # (N,)
        # soft target y_i
        with torch.no_grad():
            logp2 = F.log_softmax(self._logits(next_obs), -1)                            # (b, N, 4)
            b, N = actions.shape
            a2 = sample_categorical(logp2.exp(), self.gen)                               # (b, N)
            q_targ = self._q([self.q1_targ, self.q2_targ], next_obs, a2)                 # (b, N, 4)
            v2 = (logp2.exp() * (q_targ - alpha[:, None] * logp2)).sum(-1)               # (b, N)
            y = rewards + a.gamma * (1.0 - terminal)[:, None] * v2                       # (b, N)
        # twin critics
        q1 = self._q([self.q1], obs, actions).gather(-1, actions.unsqueeze(-1)).squeeze(-1)  # (b, N)
        q2 = self._q([self.q2], obs, actions).gather(-1, actions.unsqueeze(-1)).squeeze(-1)  # (b, N)
        L_q = F.mse_loss(q1, y) + F.mse_loss(q2, y)
        self.q_opt.zero_grad(set_to_none=True)
        L_q.backward()
        nn.utils.clip_grad_norm_([*self.q1.parameters(), *self.q2.parameters()], a.max_grad_norm)
        self.q_opt.step()
        self.critic_steps += 1
        if self.critic_steps <= a.sac.critic_warmup_steps:      # critics alone: the actors wait for a fitted Q
            self._polyak()
            return {"q_loss": float(L_q.detach()), "alpha": float(alpha.mean())}
        # actors, simultaneously
        logp = F.log_softmax(self._logits(obs), -1)                                      # (b, N, 4)
        p = logp.exp()
        with torch.no_grad():
            q = self._q([self.q1, self.q2], obs, actions)                                # (b, N, 4)
        L_pi = (p * (alpha[:, None] * logp - q)).sum(-1).mean()
        for opt in self.actor_opts:
            opt.zero_grad(set_to_none=True)
        L_pi.backward()
        for actor, opt in zip(self.actors, self.actor_opts):
            nn.utils.clip_grad_norm_(actor.parameters(), a.max_grad_norm)
            opt.step()
        # temperatures
        entropy = -(p * logp).sum(-1).detach()                                           # (b, N)
        L_alpha = (self.log_alpha[None, :] * (entropy - self.target_entropy)).mean()
        self.alpha_opt.zero_grad(set_to_none=True)
        L_alpha.backward()
        self.alpha_opt.step()
        self._polyak()
        return {"q_loss": float(L_q.detach()), "policy_loss": float(L_pi.detach()), "entropy": float(entropy.mean()),
                "alpha": float(alpha.mean())}

    @torch.no_grad()
    def _polyak(self) -> None:
        """Polyak averaging of the target critics, after every critic step."""
        for net, targ in ((self.q1, self.q1_targ), (self.q2, self.q2_targ)):
            for p_, pt in zip(net.parameters(), targ.parameters()):
                pt.lerp_(p_, self.cfg.algo.sac.tau)

    # ------------------------------------------------------------------ state
    def policy_state(self) -> dict:
        return {"shared": self.shared_actor, "actors": [actor.state_dict() for actor in self.actors]}

    def state_dict(self) -> dict:
        return {"actors": [actor.state_dict() for actor in self.actors],
                "q1": self.q1.state_dict(), "q2": self.q2.state_dict(),
                "q1_targ": self.q1_targ.state_dict(), "q2_targ": self.q2_targ.state_dict(),
                "log_alpha": self.log_alpha.detach().clone(),
                "actor_opts": [opt.state_dict() for opt in self.actor_opts],
                "q_opt": self.q_opt.state_dict(), "alpha_opt": self.alpha_opt.state_dict(),
                "replay": self.replay.state_dict() if self.cfg.algo.sac.replay_in_checkpoint else None,
                "env_steps": self.env_steps, "critic_steps": self.critic_steps}

    def load_state_dict(self, state: dict) -> None:
        for actor, sd in zip(self.actors, state["actors"], strict=True):
            actor.load_state_dict(sd)
        for k in ("q1", "q2", "q1_targ", "q2_targ"):
            getattr(self, k).load_state_dict(state[k])
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])
        for opt, sd in zip(self.actor_opts, state["actor_opts"], strict=True):
            opt.load_state_dict(sd)
        self.q_opt.load_state_dict(state["q_opt"])
        self.alpha_opt.load_state_dict(state["alpha_opt"])
        if state.get("replay") is not None:    # else written with algo.sac.replay_in_checkpoint: false: it refills
            self.replay.load_state_dict(state["replay"])
        self.env_steps = int(state["env_steps"])
        self.critic_steps = int(state.get("critic_steps", 0))   # absent in states written before the warm-up existed

    def parameters_vector(self) -> torch.Tensor:
        mods = [*self.actors, self.q1, self.q2]
        return torch.cat([p.detach().flatten() for m in mods for p in m.parameters()] + [self.log_alpha.detach()])

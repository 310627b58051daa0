"""HCT, HAPPO and HAPPO-NC (paper §IV-B, eqs. 6-12): one actor per agent, sequential updates.

One class, three names; what differs is the config (`configs/<name>.yaml`):

    hct        env.collision: forbid   curriculum on (eqs. 3-4, applied by the trainer)
    happo      env.collision: reset    no curriculum: a collision ends the training episode
    happo_nc   env.collision: forbid   no curriculum

Per iteration, read top to bottom:
  1. GAE [25] over the rollout -> A_pi(s, a) and R.
       algo.critic_input: agent   per agent, on its own reward r_i (or the team mean with
                                  algo.ppo.team_reward), V(o_i) of its own map; truncated episodes bootstrap
                                  from V of their final observation.
       algo.critic_input: team    one joint A(s, a) per environment on the team reward (mean over agents),
                                  V(s) of the team state (network.team_state: the shared map with every
                                  agent marked, plus the fraction of the step limit used). With time in
                                  the state a step limit is a true termination, so nothing is bootstrapped.
  2. A is normalised over the whole rollout (all agents) before the factor is applied.
  3. A fresh random agent order (algo.ppo.fixed_order: false). For the m-th agent in it:
        M = factor * A                                      eq. 10
        algo.ppo.epochs passes of minibatches (algo.minibatch_size samples) on L^policy (eq. 9) - c_ent H(pi)
        factor *= pi_new(a^m|o^m) / pi_old(a^m|o^m)           after its update, detached, per sample
     With the team critic A is the joint advantage that HAPPO's derivation multiplies the factor by.
  4. The critic on L^value (eqs. 11-12): Huber with delta, value clipping with c, on normalised
     returns when algo.ppo.value_norm.
Every network step clips the global gradient norm to algo.max_grad_norm. Forward passes run under
bf16 autocast where `train.precision` resolves to bf16 (hmasar_ti/precision.py); log-probabilities,
values, losses and reductions stay fp32. The diagnostics of an update (losses, entropy per agent,
approx-KL and clip fraction over every minibatch, gradient norms before clipping, the factor's mean and
std at each position of the agent order, the critic's explained variance) accumulate in one device
tensor that is read once.
"""
from __future__ import annotations

import torch
import torch.nn as nn

from ..network import Actor, Critic, critic_channels, sample_categorical, stacked_logits, team_state
from ..precision import autocast, resolve_precision
from .registry import load_actors, register
from .losses import (clipped_surrogate, clipped_value_loss, compute_gae, explained_variance, normalize, policy_stats,
                     update_factor, weighted_advantage)
from .rollout import Rollout
from .value_norm import ValueNorm


class Diagnostics:
    """Named scalar accumulators in one device tensor: add() without host syncs, read() once."""

    def __init__(self, names: list[str], device: torch.device):
        self.index = {n: i for i, n in enumerate(names)}
        self.sums = torch.zeros(len(names), dtype=torch.float64, device=device)
        self.counts = torch.zeros(len(names), dtype=torch.float64, device=device)

    def add(self, name: str, value: torch.Tensor | float) -> None:
        i = self.index[name]
        self.sums[i] += value.detach().double() if isinstance(value, torch.Tensor) else float(value)
        self.counts[i] += 1

    def read(self) -> dict[str, float]:
        means, counted = torch.stack([self.sums / self.counts.clamp(min=1), self.counts]).tolist()  # one host read
        return {n: (means[i] if counted[i] else float("nan")) for n, i in self.index.items()}


@register("hct")
@register("happo")
@register("happo_nc")
class HAPPO:
    shared_actor = False
    world = None   # hmasar_ti.distributed.World under torchrun (World.bind sets it): gradients, agent order, value norm over the ranks

    def __init__(self, cfg, device: torch.device, generator: torch.Generator):
        a = cfg.algo
        self.cfg, self.device, self.gen = cfg, device, generator
        self.num_agents = N = cfg.env.num_agents
        if a.share_actor != self.shared_actor:
            raise ValueError(f"algo.name={a.name} uses {'one shared actor' if self.shared_actor else 'one actor per agent'};"
                             f" set algo.share_actor={str(self.shared_actor).lower()} (or pick another algorithm)")
        self.precision = resolve_precision(cfg.train.precision, device)
        self.team_critic = a.critic_input == "team"
        self.privileged_critic = bool(a.critic_privileged)
        if self.privileged_critic and not self.team_critic:
            raise ValueError("algo.critic_privileged: true needs algo.critic_input: team (the privileged planes are "
                             f"the team state's), got algo.critic_input: {a.critic_input}")
        self.batched_act = a.batched_act == "stacked" or (a.batched_act == "auto" and device.type == "cuda")
        self.actors = nn.ModuleList(self.make_actor(cfg) for _ in range(1 if self.shared_actor else N)).to(device)
        self.critic = Critic.from_config(cfg, in_channels=critic_channels(self.team_critic, self.privileged_critic)).to(device)
        self.actor_opts = [torch.optim.Adam(actor.parameters(), lr=a.lr, eps=a.adam_eps) for actor in self.actors]
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=a.critic_lr, eps=a.adam_eps)
        self.value_norm = ValueNorm().to(device) if a.ppo.value_norm else None
        self.iteration = 0          # updates done (imitate's beta; in the resume state)
        self.labels = None          # the teacher labelling the rollout (imitate; bind_env)

    @staticmethod
    def make_actor(cfg) -> nn.Module:
        """One actor network (hct_goal's scores goal candidates instead)."""
        return Actor.from_config(cfg)

    def bind_env(self, env) -> None:
        """Called by the trainer once the env exists (imitate binds its teacher here)."""

    # ------------------------------------------------------------------ acting
    def actor_of(self, agent: int) -> Actor:
        return self.actors[0 if self.shared_actor else agent]

    def autocast(self):
        return autocast(self.device, self.precision)

    def minibatch(self, n: int) -> int:
        """Samples per gradient step: algo.minibatch_size, or all n when that is 0."""
        a = self.cfg.algo
        return a.minibatch_size if a.minibatch_size > 0 else n

    def chunk_size(self, n: int) -> int:
        """Samples per forward/backward pass (algo.micro_batch; a minibatch's gradient is accumulated over
        such chunks) and per no-grad chunk. Bounds the activations' memory; does not change the maths."""
        a = self.cfg.algo
        return a.micro_batch if a.micro_batch > 0 else self.minibatch(n)

    def _logits(self, obs: torch.Tensor) -> torch.Tensor:
        """obs (B, N, S, S) -> logits (B, N, 4) of every agent's actor (fp32 out)."""
        B, N = obs.shape[:2]
        with self.autocast():
            if self.shared_actor:
                return self.actors[0](obs.flatten(0, 1)).float().view(B, N, -1)
            if self.batched_act:
                return stacked_logits(list(self.actors), obs).float()
            return torch.stack([self.actors[i](obs[:, i]).float() for i in range(N)], 1)

    def critic_input(self, obs: torch.Tensor, time_frac: torch.Tensor | None,
                     privileged: torch.Tensor | None) -> torch.Tensor:
        """What the critic reads: the team state (B, 2[+P], S, S) or the agents' maps (B*N, S, S)."""
        if not self.team_critic:
            return obs.flatten(0, 1)
        return team_state(obs, time_frac, privileged if self.privileged_critic else None)

    def values_of(self, obs: torch.Tensor, time_frac: torch.Tensor | None,
                  privileged: torch.Tensor | None = None) -> torch.Tensor:
        """Critic output (normalised scale): obs (B, N, S, S), time_frac (B,), privileged (B, P, S, S) ->
        (B, N) (team: one value per environment, repeated over the agents). In chunks, for memory."""
        B, N = obs.shape[:2]
        if self.team_critic and time_frac is None:
            raise ValueError("the team critic (algo.critic_input: team) needs time_frac (B,): the share of the "
                             "step limit used, a plane of its input")
        if self.privileged_critic and privileged is None:
            raise ValueError("the privileged critic (algo.critic_privileged: true) needs privileged (B, P, S, S): "
                             "env.privileged_state, planes of its input")
        step = self.chunk_size(B)
        out = []
        with self.autocast():
            for s in range(0, B, step):
                o = obs[s:s + step]
                if self.team_critic:
                    p = privileged[s:s + step] if self.privileged_critic else None
                    v = self.critic(self.critic_input(o, time_frac[s:s + step], p))      # (b,)
                    out.append(v[:, None].expand(-1, N))
                else:
                    out.append(self.critic(o.flatten(0, 1)).view(-1, N))                  # (b, N)
        return torch.cat(out)

    @torch.no_grad()
    def act(self, obs: torch.Tensor, time_frac: torch.Tensor | None = None, t: int | None = None,
            privileged: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """obs (E, N, S, S), time_frac (E,), privileged (E, P, S, S) (the critic's alone) -> actions (E, N)
        int64, log pi(a|o) (E, N), values (E, N); t, the rollout slot, is for algorithms that label it (imitate)."""
        logits = self._logits(obs)                                                   # (E, N, 4)
        logp_all = torch.log_softmax(logits, -1)                                     # (E, N, 4) fp32
        actions = sample_categorical(logp_all.exp(), self.gen)                       # (E, N)
        logp = logp_all.gather(-1, actions.unsqueeze(-1)).squeeze(-1)                # (E, N)
        return actions, logp, self.values_of(obs, time_frac, privileged)

    def _denorm(self, v: torch.Tensor) -> torch.Tensor:
        return self.value_norm.denormalize(v) if self.value_norm is not None else v

    @torch.no_grad()
    def _final_values(self, buf: Rollout) -> torch.Tensor:
        """V(final obs) in return units (T, E, N) where an episode was truncated, 0 elsewhere (one sync).
        The team critic sees time, so a truncation is a termination: all zeros."""
        T, E, N = buf.shape
        out = torch.zeros((T, E, N), device=self.device)
        if self.team_critic:
            return out
        t_idx, e_idx = (buf.dones & buf.truncated).nonzero(as_tuple=True)               # (F,), (F,)
        if t_idx.numel():
            final = buf.final_obs[t_idx, e_idx]                                         # (F, N, S, S)
            out[t_idx, e_idx] = self._denorm(self.values_of(final, None))
        return out

    # ------------------------------------------------------------------ update
    def diagnostics(self) -> Diagnostics:
        N = self.num_agents
        names = ["policy_loss", "entropy", "approx_kl", "clip_fraction", "value_loss", "explained_variance",
                 "grad_norm_critic", "value_mean", "return_mean", "factor_std"]
        names += [f"{k}_{i}" for i in range(N) for k in ("entropy_agent", "grad_norm_actor")]
        names += [f"{k}_{m}" for m in range(N) for k in ("factor_mean_pos", "factor_std_pos")]
        return Diagnostics(names, self.device)

    def extra_fields(self) -> list[str]:
        """metrics.csv columns this algorithm adds beyond the trainer's."""
        base = {"policy_loss", "entropy", "approx_kl", "clip_fraction", "value_loss"}
        return [n for n in self.diagnostics().index if n not in base]

    def advantages(self, buf: Rollout, diag: Diagnostics) -> dict[str, torch.Tensor]:
        """Step 1-2: GAE and the critic's targets. Returns obs (B, N, S, S), time_frac (B,), actions,
        logp and adv (B, N) (normalised), and the critic's old values and returns ((B*N,) or (B,) team)."""
        a = self.cfg.algo
        T, E, N = buf.shape
        B = T * E
        S = buf.obs.shape[-1]
        # 1. GAE in return units
        with torch.no_grad():
            values = self._denorm(buf.values)                                           # (T, E, N)
            last_values = self._denorm(self.values_of(buf.next_obs, buf.next_time_frac, buf.next_privileged))  # (E, N)
            final_values = self._final_values(buf)                                      # (T, E, N)
        dones = buf.dones                                                               # (T, E)
        truncated = torch.zeros_like(buf.truncated) if self.team_critic else buf.truncated  # (T, E)
        if self.team_critic:
            rewards = buf.rewards.mean(-1)                                              # (T, E) team reward
            adv, returns = compute_gae(rewards, values[..., 0], dones, truncated, last_values[:, 0],
                                       final_values[..., 0], a.gamma, a.ppo.gae_lambda)     # (T, E) each
            adv_agents = adv.unsqueeze(-1).expand(T, E, N)                              # (T, E, N) joint A
            critic_old, value_pred = buf.values[..., 0].reshape(B), values[..., 0]
        else:
            rewards = buf.rewards                                                       # (T, E, N)
            if a.ppo.team_reward:
                rewards = rewards.mean(-1, keepdim=True).expand(T, E, N)
            adv_agents, returns = compute_gae(rewards, values, dones.unsqueeze(-1).expand(T, E, N),
                                              truncated.unsqueeze(-1).expand(T, E, N), last_values,
                                              final_values, a.gamma, a.ppo.gae_lambda)   # (T, E, N) each
            critic_old, value_pred = buf.values.reshape(B * N), values
        diag.add("explained_variance", explained_variance(value_pred.reshape(-1), returns.reshape(-1)))
        diag.add("value_mean", value_pred.mean())
        diag.add("return_mean", returns.mean())
        # 2. normalise A over the rollout, before the factor of eq. 10
        if a.ppo.normalize_advantages:
            adv_agents = normalize(adv_agents)
        return {"obs": buf.obs.view(B, N, S, S), "time_frac": buf.time_frac.reshape(B),
                "privileged": buf.privileged.flatten(0, 1),
                "actions": buf.actions.view(B, N), "logp": buf.logp.view(B, N), "adv": adv_agents.reshape(B, N),
                "critic_old": critic_old, "returns": returns.reshape(-1)}

    def update(self, buf: Rollout) -> dict[str, float]:
        diag = self.diagnostics()
        x = self.advantages(buf, diag)
        self.update_actors(x["obs"], x["actions"], x["logp"], x["adv"], diag)               # 3.
        self.update_critic(x["obs"], x["time_frac"], x["critic_old"], x["returns"], diag, privileged=x["privileged"])  # 4.
        self.iteration += 1
        return diag.read()

    def _minibatches(self, n: int) -> tuple[torch.Tensor, ...]:
        perm = torch.randperm(n, generator=self.gen, device=self.device)               # (n,)
        return perm.split(self.minibatch(n))

    def _step(self, opt: torch.optim.Optimizer, module: nn.Module, loss: torch.Tensor) -> torch.Tensor:
        """One optimiser step; returns the gradient norm before clipping (a device scalar)."""
        opt.zero_grad(set_to_none=True)
        loss.backward()
        return self._apply(opt, module)

    def _accumulated_step(self, opt: torch.optim.Optimizer, module: nn.Module, n: int, loss_of) -> torch.Tensor:
        """One optimiser step on a minibatch of n samples whose gradient is accumulated over chunks of
        chunk_size(n): loss_of(start, stop) returns the mean loss over samples start..stop-1. The same
        gradient as one pass over the minibatch, with the activations of one chunk alive at a time."""
        opt.zero_grad(set_to_none=True)
        step = self.chunk_size(n)
        for s in range(0, n, step):
            stop = min(s + step, n)
            (loss_of(s, stop) * ((stop - s) / n)).backward()
        return self._apply(opt, module)

    def _apply(self, opt: torch.optim.Optimizer, module: nn.Module) -> torch.Tensor:
        if self.world is not None:
            self.world.average_gradients(module)           # torchrun: the mean gradient of every rank's samples
        norm = nn.utils.clip_grad_norm_(module.parameters(), self.cfg.algo.max_grad_norm)
        opt.step()
        return norm

    @torch.no_grad()
    def _log_prob(self, actor: Actor, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """log pi(a|o) (B,) in minibatch-sized chunks, to bound memory."""
        step = self.chunk_size(obs.shape[0])
        with self.autocast():
            return torch.cat([actor.log_prob(obs[s:s + step], actions[s:s + step])
                              for s in range(0, obs.shape[0], step)])

    def _policy_step(self, actor: Actor, opt, obs, actions, old_logp, M, diag: Diagnostics, agent: int | None):
        """One minibatch of eq. 9 for `actor`: obs (b, S, S), actions (b,), old_logp (b,), M (b,)."""
        a = self.cfg.algo

        def loss_of(s: int, e: int) -> torch.Tensor:
            with self.autocast():
                logits = actor(obs[s:e])                                               # (c, 4)
                logp = actor.log_prob_from_logits(logits, actions[s:e])                # (c,) fp32
                entropy = actor.entropy_from_logits(logits)                            # (c,) fp32
            L_policy = clipped_surrogate(logp, old_logp[s:e], M[s:e], a.ppo.clip)          # eq. 9
            with torch.no_grad():
                diag.add("policy_loss", L_policy)
                diag.add("entropy", entropy.mean())
                for name, value in policy_stats(logp, old_logp[s:e], a.ppo.clip).items():
                    diag.add(name, value)
                if agent is not None:
                    diag.add(f"entropy_agent_{agent}", entropy.mean())
            loss = L_policy - a.entropy_coef * entropy.mean()
            return loss

        norm = self._accumulated_step(opt, actor, obs.shape[0], loss_of)
        if agent is not None:
            diag.add(f"grad_norm_actor_{agent}", norm)

    def agent_order(self, N: int) -> list[int]:
        """The order of the sequential update: 0..N-1 with algo.ppo.fixed_order, else a fresh random one (under
        torchrun rank 0's, so every rank updates the same agent)."""
        if self.cfg.algo.ppo.fixed_order:
            return list(range(N))
        order = torch.randperm(N, generator=self.gen, device=self.device).tolist()
        return order if self.world is None else self.world.broadcast(order)

    @staticmethod
    def note_factor(diag: Diagnostics, pos: int, factor: torch.Tensor) -> None:
        """The eq. 10 factor's mean and spread before the update of the pos-th agent in the order."""
        diag.add(f"factor_mean_pos_{pos}", factor.mean())
        diag.add(f"factor_std_pos_{pos}", factor.std(correction=0))

    def update_actors(self, obs: torch.Tensor, actions: torch.Tensor, old_logp: torch.Tensor,
                      adv: torch.Tensor, diag: Diagnostics | None = None) -> Diagnostics:
        """Sequential update (3.). obs (B, N, S, S), actions (B, N), old_logp (B, N), adv (B, N)."""
        a = self.cfg.algo
        diag = diag if diag is not None else self.diagnostics()
        B, N = actions.shape
        factor = torch.ones(B, device=self.device)                   # (B,) empty product for the first agent
        for pos, m in enumerate(self.agent_order(N)):
            self.note_factor(diag, pos, factor)
            actor, opt = self.actors[m], self.actor_opts[m]
            for _ in range(a.ppo.epochs):
                for mb in self._minibatches(B):
                    M = weighted_advantage(factor[mb], adv[mb, m])                      # (b,) eq. 10
                    self._policy_step(actor, opt, obs[mb, m], actions[mb, m], old_logp[mb, m], M, diag, m)
            if a.ppo.sequential:
                new_logp = self._log_prob(actor, obs[:, m], actions[:, m])              # (B,) after the update
                factor = update_factor(factor, new_logp, old_logp[:, m])                # (B,) pi_bar / pi
        diag.add("factor_std", factor.std(correction=0))
        return diag

    def update_critic(self, obs: torch.Tensor, time_frac: torch.Tensor, old_values: torch.Tensor,
                      returns: torch.Tensor, diag: Diagnostics | None = None, epochs: int | None = None,
                      privileged: torch.Tensor | None = None) -> Diagnostics:
        """L^value (eqs. 11-12). obs (B, N, S, S), privileged (B, P, S, S) where the critic reads it;
        old_values and returns (B*N,) per agent or (B,) team, old_values as stored (normalised scale)."""
        a = self.cfg.algo
        diag = diag if diag is not None else self.diagnostics()
        B, N, S = obs.shape[0], obs.shape[1], obs.shape[-1]
        if self.value_norm is not None:
            self.value_norm.update(returns if self.world is None else self.world.all_gather_cat(returns))
            target = self.value_norm.normalize(returns)
        else:
            target = returns
        flat = None if self.team_critic else obs.reshape(B * N, S, S)                  # (B*N, S, S)
        for _ in range(a.ppo.epochs if epochs is None else epochs):
            for mb in self._minibatches(target.shape[0]):
                def loss_of(s: int, e: int, mb=mb) -> torch.Tensor:
                    idx = mb[s:e]
                    with self.autocast():
                        x = (self.critic_input(obs[idx], time_frac[idx], privileged[idx] if self.privileged_critic else None)
                             if self.team_critic else flat[idx])
                        v = self.critic(x)                                              # (c,) fp32
                    L_value = clipped_value_loss(v, old_values[idx], target[idx], a.ppo.value_clip, a.ppo.huber_delta)
                    diag.add("value_loss", L_value.detach())
                    return L_value
                diag.add("grad_norm_critic", self._accumulated_step(self.critic_opt, self.critic, mb.numel(), loss_of))
        return diag

    # ------------------------------------------------------------------ state
    def policy_state(self) -> dict:
        """What evaluation needs: the actor weights."""
        return {"shared": self.shared_actor, "actors": [actor.state_dict() for actor in self.actors]}

    def state_dict(self) -> dict:
        return {"actors": [actor.state_dict() for actor in self.actors],
                "critic": self.critic.state_dict(),
                "actor_opts": [opt.state_dict() for opt in self.actor_opts],
                "critic_opt": self.critic_opt.state_dict(),
                "value_norm": None if self.value_norm is None else self.value_norm.state_dict(),
                "iteration": self.iteration,
                **({"teacher": self.labels.state_dict()} if self.labels is not None else {})}

    def load_state_dict(self, state: dict) -> None:
        for actor, sd in zip(self.actors, state["actors"], strict=True):
            actor.load_state_dict(sd)
        self.critic.load_state_dict(state["critic"])
        for opt, sd in zip(self.actor_opts, state["actor_opts"], strict=True):
            opt.load_state_dict(sd)
        self.critic_opt.load_state_dict(state["critic_opt"])
        if self.value_norm is not None:
            self.value_norm.load_state_dict(state["value_norm"])
        self.iteration = int(state.get("iteration", 0))
        if self.labels is not None:
            self.labels.load_state_dict(state.get("teacher", {}))

    def warm_start(self, state: dict, source: str) -> None:
        """Start from another run's networks (`algo.warm_start.init_from`): actors (one may initialise all N) and
        critic and value normaliser; the optimisers stay fresh. `state` is a checkpoint's algo_state, or
        {"actors": [...]} from a model checkpoint (then the critic stays fresh)."""
        load_actors(self.actors, state["actors"], source)
        critic = state.get("critic")
        if critic is not None:
            try:
                self.critic.load_state_dict(critic)
            except RuntimeError as exc:
                raise ValueError(f"algo.warm_start.init_from {source}: its critic does not fit this run's (algo.critic_input "
                                 f"must match): {str(exc).splitlines()[0]}") from None
            if self.value_norm is not None and state.get("value_norm") is not None:
                self.value_norm.load_state_dict(state["value_norm"])

    def parameters_vector(self) -> torch.Tensor:
        """Every trained parameter in one flat tensor (tests compare runs with it)."""
        return torch.cat([p.detach().flatten() for p in [*self.actors.parameters(), *self.critic.parameters()]])

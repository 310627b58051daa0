"""HCT at the goal level (`algo.name: hct_goal`, configs/hct_goal.yaml): HCT's sequential update of one
actor per agent, where an action is the choice of a goal among C candidates (hmasar_ti/policies/goal.py).

Per step, in N rounds, the round's agent (Burgard's winner under the `belief` planner's utility) draws a
candidate from softmax(prior / T + correction) of its own actor (hmasar_ti.network.GoalActor), seeing in
its candidates' features the goals its teammates chose in the earlier rounds; every agent then steps
towards its goal. The rollout keeps each agent's candidates, their mask, the choice and its log-prob.

Per iteration, read top to bottom:
  1. GAE on the team reward with the team critic V(s) (HAPPO.advantages; algo.critic_input: team, the
     shared map with every agent marked and the share of the step limit used) -> A(s, a), normalised.
  2. For the first algo.goal.critic_warmup_iterations iterations the critic alone learns: the untrained
     actors are the planner, and an unfitted critic's advantages would only push them off it. With
     algo.goal.imitation_iterations = K > 0 the actors instead learn, for the first K iterations, to
     imitate the planner's choice (slot 0, belief's goal) on the states their own rollouts visit
     (DAgger): the warm start of the network without the planner's utility in its logits
     (goal.prior_logits: false), the ablation of docs/goal-policy.md.
  3. A fresh random agent order; for the m-th agent in it (eq. 10):
        M = factor * A
        algo.ppo.epochs passes of minibatches on L^policy (eq. 9) - c_ent H(pi) + c_kl KL(pi || pi_planner)
        factor *= pi_new(g^m | .) / pi_old(g^m | .)
     pi_planner = softmax(prior / T), the untrained policy; c_kl = algo.goal.prior_kl_coef, decaying linearly
     to 0 over algo.goal.prior_kl_iterations iterations. The teammates' earlier choices are part of agent m's
     recorded candidates, so pi^m's ratio is computed on what it saw, and the joint ratio is the product.
  4. The critic (HAPPO.update_critic).
"""
from __future__ import annotations

import torch

from ..kernels.goal_candidates import FEATURES
from ..network import GoalActor, sample_categorical
from ..policies.goal import GoalRounds, round_logits
from .happo import HAPPO, Diagnostics
from .losses import clipped_surrogate, policy_stats, update_factor, weighted_advantage
from .registry import register
from .rollout import Rollout


def goal_log_probs(actor: GoalActor, feats: torch.Tensor, mask: torch.Tensor):
    """feats (b, C, F), mask (b, C) -> log pi (b, C) fp32 (-inf at unused slots) and the planner's
    log-probabilities (b, C)."""
    usable = GoalActor.usable(mask)
    logp_all = torch.log_softmax(actor(feats, mask).float(), -1)
    prior = torch.log_softmax(actor.prior(feats.float(), usable), -1)
    return logp_all, prior


def masked_sum(p: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """sum_c p_c x_c over the slots with p_c > 0, (b,): x's -inf (or -inf - -inf) at unused slots is filled
    before the product, so that neither the sum nor its gradient meets a NaN."""
    return (p * x.masked_fill(p <= 0, 0.0)).sum(-1)


@register("hct_goal")
class HCTGoal(HAPPO):
    make_actor = staticmethod(GoalActor.from_config)

    def bind_env(self, env) -> None:
        self.env = env
        self.rounds = GoalRounds(env, self.cfg)
        T, E, N, C = self.cfg.algo.rollout_steps, env.num_envs, env.num_agents, self.rounds.cand.shape[1]
        dev = self.device
        self.feats = torch.zeros((T, E, N, C, FEATURES), device=dev)     # each agent's candidates at t
        self.mask = torch.zeros((T, E, N, C), dtype=torch.bool, device=dev)
        self.choice = torch.zeros((T, E, N), dtype=torch.int64, device=dev)
        self.logp = torch.zeros((T, E, N), device=dev)
        self._all = torch.ones(E, dtype=torch.uint8, device=dev)
        self._rows = torch.arange(E, device=dev)

    # ------------------------------------------------------------------ acting
    @torch.no_grad()
    def act(self, obs: torch.Tensor, time_frac: torch.Tensor | None = None, t: int | None = None,
            privileged: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The env's next actions (E, N) int64 by N rounds of goal choices, the log-prob of each agent's
        choice (E, N) and the team value (E, N); obs (E, N, S, S) and time_frac (E,) feed the critic, t is
        the rollout slot the rounds are recorded in."""
        t = 0 if t is None else t

        def choose(r: int, round_agent, cand, feats):
            mask = cand >= 0                                                       # (E, C)
            with self.autocast():
                logits = round_logits(self.actors, round_agent, cand, feats).float()
            logp_all = torch.log_softmax(logits, -1)                               # (E, C)
            choice = sample_categorical(logp_all.exp(), self.gen)                  # (E,)
            a = round_agent.long()          # every env is active in training, so every round has its agent
            self.feats[t, self._rows, a] = feats
            self.mask[t, self._rows, a] = mask
            self.choice[t, self._rows, a] = choice
            self.logp[t, self._rows, a] = logp_all.gather(-1, choice.unsqueeze(-1)).squeeze(-1)
            return choice

        actions = self.rounds.decide(self.env, self._all, choose)
        return actions.long(), self.logp[t].clone(), self.values_of(obs, time_frac, privileged)

    # ------------------------------------------------------------------ update
    def diagnostics(self) -> Diagnostics:
        d = super().diagnostics()
        return Diagnostics(list(d.index) + ["prior_kl", "prior_kl_coef", "imitation_loss", "imitation_accuracy"],
                           self.device)

    def prior_kl_coef(self) -> float:
        a = self.cfg.algo
        if a.goal.prior_kl_iterations <= 0:
            return float(a.goal.prior_kl_coef)
        return float(a.goal.prior_kl_coef) * max(0.0, 1.0 - self.iteration / a.goal.prior_kl_iterations)

    def update(self, buf: Rollout) -> dict[str, float]:
        diag = self.diagnostics()
        x = self.advantages(buf, diag)                                              # 1.
        if self.iteration < self.cfg.algo.goal.imitation_iterations:                # 2.
            self.imitate_planner(diag)
        elif self.iteration >= self.cfg.algo.goal.critic_warmup_iterations:
            self.update_goal_actors(x["adv"], diag)                                 # 3.
        self.update_critic(x["obs"], x["time_frac"], x["critic_old"], x["returns"], diag, privileged=x["privileged"])  # 4.
        self.iteration += 1
        return diag.read()

    def update_goal_actors(self, adv: torch.Tensor, diag: Diagnostics) -> None:
        """Step 3 on the recorded rounds; adv (B, N) normalised."""
        a = self.cfg.algo
        T, E, N, C, F = self.feats.shape
        B = T * E
        feats, mask = self.feats.view(B, N, C, F), self.mask.view(B, N, C)
        choice, old_logp = self.choice.view(B, N), self.logp.view(B, N)
        kl_coef = self.prior_kl_coef()
        diag.add("prior_kl_coef", kl_coef)
        factor = torch.ones(B, device=self.device)
        for pos, m in enumerate(self.agent_order(N)):
            self.note_factor(diag, pos, factor)
            actor, opt = self.actors[m], self.actor_opts[m]
            for _ in range(a.ppo.epochs):
                for mb in self._minibatches(B):
                    f, k, c, old = feats[mb, m], mask[mb, m], choice[mb, m], old_logp[mb, m]
                    M = weighted_advantage(factor[mb], adv[mb, m])                 # (b,) eq. 10

                    def loss_of(s: int, e: int, f=f, k=k, c=c, old=old, M=M) -> torch.Tensor:
                        with self.autocast():
                            logp_all, prior = goal_log_probs(actor, f[s:e], k[s:e])   # (c, C) x2
                        logp = logp_all.gather(-1, c[s:e].unsqueeze(-1)).squeeze(-1)   # (c,)
                        p = logp_all.exp()
                        entropy = -masked_sum(p, logp_all)                              # (c,)
                        kl = masked_sum(p, logp_all - prior)                            # (c,) KL(pi || planner)
                        L_policy = clipped_surrogate(logp, old[s:e], M[s:e], a.ppo.clip)   # eq. 9
                        with torch.no_grad():
                            diag.add("policy_loss", L_policy)
                            diag.add("entropy", entropy.mean())
                            diag.add(f"entropy_agent_{m}", entropy.mean())
                            diag.add("prior_kl", kl.mean())
                            for name, value in policy_stats(logp, old[s:e], a.ppo.clip).items():
                                diag.add(name, value)
                        return L_policy - a.entropy_coef * entropy.mean() + kl_coef * kl.mean()

                    diag.add(f"grad_norm_actor_{m}", self._accumulated_step(opt, actor, mb.numel(), loss_of))
            if a.ppo.sequential:
                with torch.no_grad(), self.autocast():
                    logp_all, _ = goal_log_probs(actor, feats[:, m], mask[:, m])
                new_logp = logp_all.gather(-1, choice[:, m].unsqueeze(-1)).squeeze(-1)  # (B,) after the update
                factor = update_factor(factor, new_logp, old_logp[:, m])
        diag.add("factor_std", factor.std(correction=0))

    def imitate_planner(self, diag: Diagnostics) -> None:
        """Step 2's imitation: each actor's cross-entropy to slot 0, belief's goal, on the rows where its
        agent had a candidate; algo.ppo.epochs passes of minibatches."""
        a = self.cfg.algo
        T, E, N, C, F = self.feats.shape
        B = T * E
        feats, mask = self.feats.view(B, N, C, F), self.mask.view(B, N, C)
        for m in range(N):
            actor, opt = self.actors[m], self.actor_opts[m]
            for _ in range(a.ppo.epochs):
                for mb in self._minibatches(B):
                    f, k = feats[mb, m], mask[mb, m]

                    def loss_of(s: int, e: int, f=f, k=k) -> torch.Tensor:
                        with self.autocast():
                            logp_all, _ = goal_log_probs(actor, f[s:e], k[s:e])
                        has = k[s:e, 0].float()                                         # (c,) a goal to copy
                        loss = -(logp_all[:, 0] * has).sum() / has.sum().clamp(min=1)
                        with torch.no_grad():
                            diag.add("imitation_loss", loss)
                            diag.add("imitation_accuracy", ((logp_all.argmax(-1) == 0).float() * has).sum()
                                     / has.sum().clamp(min=1))
                        return loss

                    diag.add(f"grad_norm_actor_{m}", self._accumulated_step(opt, actor, mb.numel(), loss_of))

    # ------------------------------------------------------------------ state
    def state_dict(self) -> dict:
        return {**super().state_dict(), "rounds": self.rounds.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        self.rounds.load_state_dict(state["rounds"])

"""Planner-guided warm start: DAgger (Ross, Gordon & Bagnell 2011) over the batched env.

`algo.name: imitate` (configs/imitate.yaml). The actors learn to act like a planner (`algo.imitation.teacher`,
default `coordinated`), online, on the states that the learner itself reaches:

  every step     the teacher plans on the env's state (its own kernels, reading the env's tensors) and
                 labels every agent's state; a mixture acts: in each (environment, agent) the teacher's
                 action with probability beta_k, the learner's sampled action otherwise, where
                 beta_k = max(teacher_floor, 1 - k / teacher_decay) at iteration k. The first
                 `probe_envs` environments always act with the learner alone: their episodes give the
                 learner-alone success rate, and their states the accuracy on the learner's own states.
  each rollout   the actor takes about `algo.imitation.epochs` x rollout / minibatch steps (samples drawn with
                 replacement) on
                     L = -log P_pi(target | o) - entropy_coef * H(pi(.|o))
                 target `action`: the teacher's action (cross-entropy); target `path` (default): every
                 move that starts a shortest path to the teacher's goal (kernels/paths.shortest_moves),
                 so that -log of their summed probability does not punish the network for a tie-break
                 between equally short moves that it cannot see (the label ambiguity a first probe hit:
                 argmax agreement plateaued at ~0.5 with one-action labels).
                 `algo.imitation.augment: d4` draws each sample under one of the grid's 8 symmetries.
                 The critic fits the GAE returns of the states visited (value loss only, `value_epochs`
                 passes), so the PPO phase that starts from this checkpoint (`algo.warm_start.init_from`) has a value.

DAgger aggregates every labelled state; here a ring buffer (`algo.imitation.buffer` environment steps,
observations stored as exact uint8 codes of the values, 3,600 bytes per agent at 60x60: 65,536
steps x 2 agents = 472 MB) keeps the recent ones, and each iteration's `algo.imitation.epochs x rollout`
samples are drawn from it uniformly, so a state is still seen about `algo.imitation.epochs` times in all but
its minibatches are no longer one rollout's correlated steps (buffer 0: the rollout alone). The result
is an ordinary train checkpoint whose actors (one shared
actor by default, `algo.share_actor: true`, which `init_from` copies into every per-agent actor) and
critic start HCT / HAPPO / MAPPO.
"""
from __future__ import annotations

import torch

from ..kernels.common import NEIGHBOURS

from ..network import sample_categorical
from .registry import register
from .happo import HAPPO, Diagnostics
from .rollout import Rollout
from .teacher import TeacherLabels, target_log_prob

PROBE_WINDOW = 32      # iterations over which the learner-alone success rate is reported
MARK_VALUES = (0.5, 1.0, -4.5, -5.5, -6.5, 5.5)                   # unknown, wall, own marks, teammate (docs/rules.md §Observation)


class ObservationCodec:
    """the observation values <-> uint8 codes, exactly: codes 0..stale_steps are the free cells'
    tau = 0.3 * min(1, age / stale_steps) (computed in float32 the way kernels/observation.py does),
    the next six are unknown, wall and the agent marks. decode(encode(obs)) == obs."""

    def __init__(self, stale_steps: int, device):
        if stale_steps + 1 + len(MARK_VALUES) > 256:
            raise ValueError(f"algo.imitation.buffer stores observations as uint8 codes, which needs "
                             f"env.stale_steps <= {255 - len(MARK_VALUES)}; got {stale_steps} (set algo.imitation.buffer=0)")
        ages = torch.arange(stale_steps + 1, dtype=torch.float32)
        inv = torch.tensor(1.0 / stale_steps, dtype=torch.float32)
        tau = torch.tensor(0.3, dtype=torch.float32) * torch.clamp(ages * inv, max=1.0)
        self.values = torch.cat([tau, torch.tensor(MARK_VALUES, dtype=torch.float32)]).to(device)   # code -> value
        order = torch.argsort(self.values)
        sorted_values = self.values[order]
        self.order = order.to(torch.uint8)
        self.bounds = (sorted_values[1:] + sorted_values[:-1]) / 2                                  # midpoints

    def encode(self, obs: torch.Tensor) -> torch.Tensor:
        return self.order[torch.bucketize(obs, self.bounds)]

    def decode(self, codes: torch.Tensor) -> torch.Tensor:
        return self.values[codes.long()]


class LabelledStates:
    """Ring buffer of (observation code, target moves, teacher action) for the actor(s), on the device.
    Shared actor: one entry per agent-sample, shape (S, S); per-agent actors: one per environment step,
    (N, S, S), so that each actor trains on its own agent's column."""

    def __init__(self, capacity: int, sample_shape: tuple[int, ...], codec: ObservationCodec, device):
        self.codec = codec
        self.obs = torch.zeros((capacity, *sample_shape), dtype=torch.uint8, device=device)
        lead = sample_shape[:-2]
        self.targets = torch.zeros((capacity, *lead, 4), dtype=torch.bool, device=device)
        self.actions = torch.zeros((capacity, *lead), dtype=torch.int64, device=device)
        self.capacity, self.ptr, self.size = capacity, 0, 0

    def add(self, obs: torch.Tensor, targets: torch.Tensor, actions: torch.Tensor) -> None:
        n = obs.shape[0]
        if n > self.capacity:
            obs, targets, actions = obs[-self.capacity:], targets[-self.capacity:], actions[-self.capacity:]
            n = self.capacity
        idx = (torch.arange(n, device=obs.device) + self.ptr) % self.capacity
        self.obs[idx] = self.codec.encode(obs)
        self.targets[idx] = targets
        self.actions[idx] = actions
        self.ptr = (self.ptr + n) % self.capacity
        self.size = min(self.size + n, self.capacity)

    def sample(self, idx: torch.Tensor):
        return self.codec.decode(self.obs[idx]), self.targets[idx], self.actions[idx]


class DihedralAugment:
    """The 8 symmetries of the square grid (rotation by k x 90 degrees, then a mirror or not), applied to a
    sampled state and to its target moves alike (`algo.imitation.augment: d4`). the world has them:
    4-connected moves, random walks and the teacher's shortest paths map onto themselves, so a rotated or
    mirrored state labelled with the rotated moves is as right a sample as the stored one: eight distinct
    states per stored one, for the same teacher labels, against fitting the buffer's states better than the
    states the learner meets next. The move permutation is derived from kernels/common.NEIGHBOURS through
    the same transform, not written out by hand."""

    COUNT = 8

    def __init__(self, device):
        probe = torch.zeros((len(NEIGHBOURS), 3, 3))
        for a, (dr, dc) in enumerate(NEIGHBOURS):
            probe[a, 1 + dr, 1 + dc] = 1.0
        inverse = []
        for g in range(self.COUNT):
            moved = self.transform(probe, g).reshape(len(NEIGHBOURS), 9).argmax(-1)
            perm = [NEIGHBOURS.index((int(m) // 3 - 1, int(m) % 3 - 1)) for m in moved]   # move a -> perm[a]
            inverse.append([perm.index(b) for b in range(len(NEIGHBOURS))])
        self.inverse = torch.tensor(inverse, dtype=torch.int64, device=device)          # (8, 4)
        self.cells = {}                       # map size S -> (8, S*S): the source cell of each cell of the image

    @staticmethod
    def transform(x: torch.Tensor, g: int) -> torch.Tensor:
        """Symmetry g in 0..7 of the last two (row, column) dimensions."""
        x = torch.rot90(x, g % 4, dims=(-2, -1))
        return x.flip(-1) if g >= 4 else x

    def moves(self, targets: torch.Tensor, g: int) -> torch.Tensor:
        """The target moves (..., 4) of a state, as moves of its image under symmetry g."""
        return targets[..., self.inverse[g]]

    def cell_index(self, size: int) -> torch.Tensor:
        """(8, size*size): entry [g, p] is the flat cell whose value symmetry g moves to flat cell p."""
        if size not in self.cells:
            flat = torch.arange(size * size, device=self.inverse.device).reshape(size, size)
            self.cells[size] = torch.stack([self.transform(flat, g).reshape(-1) for g in range(self.COUNT)])
        return self.cells[size]

    def __call__(self, obs: torch.Tensor, targets: torch.Tensor, gen: torch.Generator):
        """obs (b, ..., S, S), targets (b, ..., 4) -> both under one symmetry per sample, drawn uniformly.
        One gather each, so no host sync on a GPU."""
        b, size = obs.shape[0], obs.shape[-1]
        g = torch.randint(0, self.COUNT, (b,), generator=gen, device=obs.device)          # (b,)
        flat = obs.reshape(*obs.shape[:-2], size * size)                                # (b, ..., S*S)
        cells = self.cell_index(size)[g].view(b, *[1] * (flat.dim() - 2), size * size)  # (b, 1.., S*S)
        out_obs = flat.gather(-1, cells.expand_as(flat)).view_as(obs)
        moves = self.inverse[g].view(b, *[1] * (targets.dim() - 2), len(NEIGHBOURS))     # (b, 1.., 4)
        return out_obs, targets.gather(-1, moves.expand_as(targets))


@register("imitate")
class Imitate(HAPPO):
    def __init__(self, cfg, device: torch.device, generator: torch.Generator):
        self.shared_actor = bool(cfg.algo.share_actor)   # either layout; HAPPO's check then agrees
        super().__init__(cfg, device, generator)      # HAPPO's state has the iteration and the teacher (labels)
        self.env = None

    # ------------------------------------------------------------------ the env and the teacher
    def bind_env(self, env) -> None:
        """Called by the trainer once the env exists: the teacher plans on it, and the buffers are sized."""
        a = self.cfg.algo
        self.env = env
        T, E, N, S = a.rollout_steps, env.num_envs, env.num_agents, env.map_size
        dev = env.device
        self.labels = TeacherLabels(self.cfg, env, T)
        if a.imitation.probe_envs >= E:
            raise ValueError(f"algo.imitation.probe_envs={a.imitation.probe_envs} must be below train.num_envs={E}: "
                             f"the other environments are where the teacher acts")
        self.probe = torch.zeros((E, 1), dtype=torch.bool, device=dev)
        self.probe[:a.imitation.probe_envs] = True                                   # (E, 1) learner-alone envs
        self.greedy = torch.zeros((T, E, N), dtype=torch.int64, device=dev)    # the learner's argmax when it acted
        # learner-alone episodes of the last PROBE_WINDOW iterations: episodes, successes, found
        self.probe_stats = torch.zeros((PROBE_WINDOW, 3), dtype=torch.float64, device=dev)
        self.buffer = None
        if a.imitation.buffer:
            shape = (S, S) if self.shared_actor else (N, S, S)
            cap = a.imitation.buffer * (N if self.shared_actor else 1)
            self.buffer = LabelledStates(cap, shape, ObservationCodec(self.cfg.env.stale_steps, dev), dev)
        self.augment = DihedralAugment(dev) if a.imitation.augment == "d4" else None

    def beta(self) -> float:
        """The teacher's share of the acting at the current iteration."""
        a = self.cfg.algo
        if a.imitation.teacher_decay == 0:
            return a.imitation.teacher_floor
        return max(a.imitation.teacher_floor, 1.0 - self.iteration / a.imitation.teacher_decay)

    @torch.no_grad()
    def act(self, obs: torch.Tensor, time_frac: torch.Tensor | None = None, t: int | None = None,
            privileged: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """obs (E, N, S, S) -> the mixture's actions (E, N), the learner's log-prob of them, values (E, N);
        labels the state at rollout slot t."""
        if self.env is None:
            raise RuntimeError("imitate: bind_env(env) must be called before act (the Trainer does it)")
        if t is None:
            raise ValueError("imitate.act needs t, the rollout slot whose labels it writes")
        teacher = self.labels.label(t)                                              # (E, N)
        logp_all = torch.log_softmax(self._logits(obs), -1)                        # (E, N, 4)
        self.greedy[t].copy_(logp_all.argmax(-1))
        learner = sample_categorical(logp_all.exp(), self.gen)                      # (E, N)
        coin = torch.rand(teacher.shape, generator=self.gen, device=teacher.device)  # (E, N)
        use_teacher = (coin < self.beta()) & ~self.probe
        actions = torch.where(use_teacher, teacher, learner)                        # (E, N)
        logp = logp_all.gather(-1, actions.unsqueeze(-1)).squeeze(-1)
        return actions, logp, self.values_of(obs, time_frac, privileged)

    def observe(self, t: int, reward: torch.Tensor, done: torch.Tensor, info) -> None:
        """The trainer's per-step hook: count the probe environments' finished episodes (on the device)."""
        d = (done & self.probe[:, 0]).double()
        self.probe_stats[self.iteration % PROBE_WINDOW] += torch.stack([d.sum(), (info.episode_success.double() * d).sum(),
                                         (info.episode_found.double() * d).sum()])

    # ------------------------------------------------------------------ update
    def diagnostics(self) -> Diagnostics:
        names = ["imitation_loss", "entropy", "accuracy", "set_accuracy", "probe_accuracy", "probe_set_accuracy",
                 "value_loss", "explained_variance", "grad_norm_critic", "grad_norm_actor", "value_mean",
                 "return_mean", "beta", "probe_episodes", "probe_success_rate", "probe_found"]
        return Diagnostics(names, self.device)

    def update(self, buf: Rollout) -> dict[str, float]:
        a = self.cfg.algo
        T, E, N = buf.shape
        B = T * E
        diag = self.diagnostics()
        x = self.advantages(buf, diag)
        obs = x["obs"]                                                              # (B, N, S, S)
        S = obs.shape[-1]
        teacher, path_set, targets = self.labels.flat()                             # (B, N), (B, N, 4) x2
        # accuracy of the policy that acted, on the states of this rollout (its argmax when acting)
        greedy = self.greedy.view(B, N)
        hit = (greedy == teacher).double()                                          # (B, N)
        in_set = path_set.gather(-1, greedy.unsqueeze(-1)).squeeze(-1).double()     # (B, N)
        probe = self.probe[:, 0].expand(T, E).reshape(B, 1).double().expand(B, N)   # (B, N)
        self._mean(diag, "accuracy", hit, None)
        self._mean(diag, "set_accuracy", in_set, None)
        self._mean(diag, "probe_accuracy", hit, probe)
        self._mean(diag, "probe_set_accuracy", in_set, probe)
        # the training samples: this rollout, or the ring buffer it joins
        if self.shared_actor:
            fresh = (obs.reshape(B * N, S, S), targets.reshape(B * N, 4), teacher.reshape(B * N))
        else:
            fresh = (obs, targets, teacher)
        if self.buffer is not None:
            self.buffer.add(*fresh)
            pool = self.buffer.size
        else:
            pool = fresh[0].shape[0]
        per_step = self.minibatch(fresh[0].shape[0])
        steps = -(-a.imitation.epochs * fresh[0].shape[0] // per_step)
        owners = [(0, self.actors[0], self.actor_opts[0])] if self.shared_actor else \
            [(i, self.actors[i], self.actor_opts[i]) for i in range(N)]
        for _ in range(steps):
            idx = torch.randint(0, pool, (per_step,), generator=self.gen, device=self.device)
            if self.buffer is not None:
                o, tgt, _ = self.buffer.sample(idx)
            else:
                o, tgt = fresh[0][idx], fresh[1][idx]
            if self.augment is not None:
                o, tgt = self.augment(o, tgt, self.gen)
            for i, actor, opt in owners:
                oi, ti = (o, tgt) if self.shared_actor else (o[:, i], tgt[:, i])   # (b, S, S), (b, 4)

                def loss_of(s: int, e: int, actor=actor, oi=oi, ti=ti) -> torch.Tensor:
                    with self.autocast():
                        logits = actor(oi[s:e]).float()                             # (c, 4)
                    logp = torch.log_softmax(logits, -1)                            # (c, 4)
                    # -log P(target): the summed probability of the target moves
                    L_imitation = -target_log_prob(logp, ti[s:e]).mean()
                    entropy = -(logp.exp() * logp).sum(-1).mean()
                    diag.add("imitation_loss", L_imitation)
                    diag.add("entropy", entropy)
                    return L_imitation - a.entropy_coef * entropy

                diag.add("grad_norm_actor", self._accumulated_step(opt, actor, oi.shape[0], loss_of))
        self.update_critic(obs, x["time_frac"], x["critic_old"], x["returns"], diag, epochs=a.imitation.value_epochs,
                           privileged=x["privileged"])
        n, succ, found = self.probe_stats.sum(0).unbind()
        diag.add("beta", self.beta())
        diag.add("probe_episodes", n)
        diag.add("probe_success_rate", torch.where(n > 0, succ / n.clamp(min=1), torch.nan))
        diag.add("probe_found", torch.where(n > 0, found / n.clamp(min=1), torch.nan))
        self.iteration += 1
        self.probe_stats[self.iteration % PROBE_WINDOW].zero_()
        return diag.read()

    @staticmethod
    def _mean(diag: Diagnostics, name: str, values: torch.Tensor, weights: torch.Tensor | None) -> None:
        """Accumulate a sample-weighted mean across minibatches (weights None = every sample)."""
        i = diag.index[name]
        if weights is None:
            diag.sums[i] += values.sum()
            diag.counts[i] += values.numel()
        else:
            diag.sums[i] += (values * weights).sum()
            diag.counts[i] += weights.sum()

    # ------------------------------------------------------------------ state
    def state_dict(self) -> dict:
        state = super().state_dict()                  # with the iteration and the teacher's planner state
        state["probe_stats"] = self.probe_stats.clone()
        # the buffer is not saved: hundreds of MB in a resume state that must be small enough to commit;
        # a resumed run refills it from its next rollouts (so with a buffer it is not bit-identical)
        return state

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        self.probe_stats.copy_(state["probe_stats"])

"""The MLP-Mixer of Fig. 4 (paper §IV-A): one agent's 60x60 timestamp map -> action logits or a value.

Layer list for `map_size=60` and the defaults of `configs/default.yaml` (`network:`):

    input                       (B, 1, 60, 60)   values of docs/rules.md §Observation (0.5, 1.0, [0, 0.3], -4.5/-5.5/-6.5, 5.5)
    conv 3x3, stride 1, pad 1   (B, 8, 60, 60)   + ReLU   full resolution: a position mark is one cell wide
    conv 2x2, stride 2          (B, 32, 30, 30)  + ReLU
    conv 5x5, stride 5          (B, 32, 6, 6)    + ReLU   non-overlapping 5x5 patches, like Mixer's patch embedding
    reshape                     (B, 32, 36)      C x (6*6), as in the paper
    channel block               (B, 32, 36)      x + MLP_36(LayerNorm_36(x)), MLP 36 -> 64 -> 36 with GELU
    transpose                   (B, 36, 32)      (6*6) x C
    token block                 (B, 36, 32)      x + MLP_32(LayerNorm_32(x)), MLP 32 -> 64 -> 32 with GELU
    LayerNorm_32, flatten       (B, 1152)
    Linear 1152 -> 64 + ReLU    (B, 64)
    Actor: Linear 64 -> 4       (B, 4)   logits of a categorical ("category layer") over up/down/left/right
    Critic: Linear 64 -> 1      (B,)     state value

The strides (1, 2, 5) divide the map by 10, so 60x60 reaches the paper's 6x6 with three
convolutions and no pooling; the 3x3 layer runs at full resolution because every mark in the
observation is a single cell. Other `map_size` values must be multiples of 10 (a map of side S gives
(S/10)^2 tokens and the MLPs are sized for that); anything else is refused at construction rather
than silently cropped.

Naming follows the paper, not Tolstikhin et al.: the paper's "channel block" runs on the (C, 36)
layout, so each channel row gets an MLP over its 36 spatial positions (what the MLP-Mixer paper calls
token mixing); its "token block" runs after the transpose, an MLP over the C channels of each of the
36 positions (Mixer's channel mixing). The order of operations is exactly the Mixer's.

Actor and critic have separate parameters (HAPPO: one actor per agent, one critic). The critic reads
either each agent's own observation (`algo.critic_input: agent`, one value per agent: the team shares
one known map, docs/rules.md §World, so each agent's map already holds the whole team's knowledge) or the team state
(`team`, configs/hct.yaml's default: `team_state`, the agents' maps merged plus a plane of the share of
the step limit used, one value per environment; `Critic(in_channels=2)`). With `algo.critic_privileged`
the team critic also sees training-time state the actors never do (the targets, the whole map).
"""
from __future__ import annotations

from typing import Sequence

import torch
import torch.nn as nn
import torch.nn.functional as F

NUM_ACTIONS = 4          # 0 up, 1 down, 2 left, 3 right (docs/rules.md §World)
CONV_KERNELS = (3, 2, 5)  # Fig. 4
CONV_STRIDES = (1, 2, 5)  # 60 -> 60 -> 30 -> 6
DOWNSAMPLE = 10           # product of CONV_STRIDES


def layer_init(layer: nn.Module, std: float = 2 ** 0.5, bias: float = 0.0) -> nn.Module:
    """Orthogonal weights (CleanRL/HARL): keeps activations' scale through ReLU stacks."""
    nn.init.orthogonal_(layer.weight, std)
    nn.init.constant_(layer.bias, bias)
    return layer


def count_parameters(module: nn.Module) -> int:
    """Number of trainable scalars."""
    return sum(p.numel() for p in module.parameters() if p.requires_grad)



def sample_categorical(probs: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
    """One draw per row of probs (..., K) -> (...) int64, reproducible with `generator`.

    argmax(p / Exp(1)) is the exponential-race form of categorical sampling that torch.multinomial
    uses inside; calling it directly avoids multinomial's argument checks, which read the tensor
    back to the host (two syncs per call on CUDA)."""
    return (probs / torch.empty_like(probs).exponential_(1, generator=generator)).argmax(-1)

class MixerBlock(nn.Module):
    """Pre-norm residual MLP over the last axis: x + W2 GELU(W1 LayerNorm(x)) (MLP-Mixer)."""

    def __init__(self, dim: int, hidden: int):
        super().__init__()
        self.norm = nn.LayerNorm(dim)
        self.fc1 = layer_init(nn.Linear(dim, hidden))
        self.fc2 = layer_init(nn.Linear(hidden, dim))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # x: (B, rows, dim); each row gets the same MLP
        return x + self.fc2(F.gelu(self.fc1(self.norm(x))))


class MixerTrunk(nn.Module):
    """Convolution blocks, channel block, token block (Fig. 4) -> a feature vector per observation."""

    def __init__(self, map_size: int = 60, conv_channels: Sequence[int] = (8, 32, 32),
                 channel_hidden: int = 64, token_hidden: int = 64, head_hidden: int = 64,
                 mixer_blocks: int = 1, in_channels: int = 1):
        super().__init__()
        if len(conv_channels) != len(CONV_KERNELS):
            raise ValueError(f"conv_channels needs {len(CONV_KERNELS)} entries (kernels {CONV_KERNELS}), "
                             f"got {list(conv_channels)}")
        if map_size < DOWNSAMPLE or map_size % DOWNSAMPLE:
            raise ValueError(f"map_size {map_size} is not a positive multiple of {DOWNSAMPLE}: the conv stack "
                             f"(strides {CONV_STRIDES}) needs it to reach an exact grid (60 -> 6x6); "
                             f"pad the maps to a multiple of {DOWNSAMPLE}")
        self.map_size = map_size
        self.grid = map_size // DOWNSAMPLE            # 6 for 60x60
        self.tokens = self.grid * self.grid           # 36
        self.channels = int(conv_channels[-1])        # 32
        self.in_channels = int(in_channels)           # 1: an agent's map; 2: the team critic's map + time plane
        layers: list[nn.Module] = []
        c_in = self.in_channels
        for c_out, k, s in zip(conv_channels, CONV_KERNELS, CONV_STRIDES):
            layers += [layer_init(nn.Conv2d(c_in, int(c_out), k, stride=s, padding=(k // 2 if s == 1 else 0))),
                       nn.ReLU()]
            c_in = int(c_out)
        # channels_last: mkldnn/cudnn run these convolutions about 1.8x faster than in NCHW (measured
        # on CPU); the full-resolution activations are what the update time is spent on
        self.convs = nn.Sequential(*layers).to(memory_format=torch.channels_last)
        # mixer_blocks > 1 repeats the (channel block, token block) pair, as Mixer stacks layers
        self.channel_blocks = nn.ModuleList(MixerBlock(self.tokens, channel_hidden) for _ in range(mixer_blocks))
        self.token_blocks = nn.ModuleList(MixerBlock(self.channels, token_hidden) for _ in range(mixer_blocks))
        self.norm = nn.LayerNorm(self.channels)
        self.fc = layer_init(nn.Linear(self.tokens * self.channels, head_hidden))
        self.out_dim = head_hidden

    def _as_image(self, obs: torch.Tensor) -> torch.Tensor:
        if obs.dim() == 3 and self.in_channels == 1:
            obs = obs.unsqueeze(1)
        if obs.dim() != 4 or obs.shape[1] != self.in_channels or obs.shape[-2:] != (self.map_size, self.map_size):
            single = f"(B, {self.map_size}, {self.map_size}) or " if self.in_channels == 1 else ""
            raise ValueError(f"observation must be {single}(B, {self.in_channels}, {self.map_size}, "
                             f"{self.map_size}), got {tuple(obs.shape)}")
        return obs.float().contiguous(memory_format=torch.channels_last)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        x = self.convs(self._as_image(obs))          # (B, C, 6, 6)
        x = x.reshape(x.shape[0], self.channels, self.tokens)  # (B, C, 36)   reshape of Fig. 4
        for channel_block, token_block in zip(self.channel_blocks, self.token_blocks):
            x = channel_block(x)                      # (B, C, 36)   MLP over the 36 positions of each channel
            x = x.transpose(1, 2)                     # (B, 36, C)
            x = token_block(x)                        # (B, 36, C)   MLP over the C channels of each position
            x = x.transpose(1, 2)                     # (B, C, 36)   back, for a further pair
        x = self.norm(x.transpose(1, 2))              # (B, 36, C)
        # flatten, not mean-pool: the action depends on where on the map things are
        return F.relu(self.fc(x.flatten(1)))          # (B, head_hidden)

    def stages(self) -> list[tuple[str, int]]:
        """(description, parameter count) of every stage in forward order; used by describe()."""
        rows: list[tuple[str, int]] = []
        for conv in (m for m in self.convs if isinstance(m, nn.Conv2d)):
            k, s, p = conv.kernel_size[0], conv.stride[0], conv.padding[0]
            rows.append((f"conv {k}x{k}, stride {s}, pad {p}, {conv.in_channels}->{conv.out_channels} + ReLU",
                         count_parameters(conv)))
        rows.append((f"reshape to (C={self.channels}, {self.grid}*{self.grid})", 0))
        for cb, tb in zip(self.channel_blocks, self.token_blocks):
            rows.append((f"channel block: x + MLP {cb.fc1.in_features}->{cb.fc1.out_features}->"
                         f"{cb.fc2.out_features} (GELU) of LayerNorm(x)", count_parameters(cb)))
            rows.append((f"transpose to ({self.tokens}, {self.channels})", 0))
            rows.append((f"token block: x + MLP {tb.fc1.in_features}->{tb.fc1.out_features}->"
                         f"{tb.fc2.out_features} (GELU) of LayerNorm(x)", count_parameters(tb)))
        rows.append((f"LayerNorm({self.channels}), flatten", count_parameters(self.norm)))
        rows.append((f"linear {self.fc.in_features}->{self.fc.out_features} + ReLU", count_parameters(self.fc)))
        return rows

    @classmethod
    def kwargs_from_config(cls, net_cfg: dict, map_size: int) -> dict:
        return dict(map_size=map_size, conv_channels=tuple(net_cfg["conv_channels"]),
                    channel_hidden=net_cfg["channel_hidden"], token_hidden=net_cfg["token_hidden"],
                    head_hidden=net_cfg["head_hidden"], mixer_blocks=net_cfg["mixer_blocks"])


class _MixerNet(nn.Module):
    head: nn.Linear
    head_name = ""

    def __init__(self, **trunk_kwargs):
        super().__init__()
        self.trunk = MixerTrunk(**trunk_kwargs)

    @classmethod
    def from_config(cls, cfg, **overrides) -> "_MixerNet":
        """Build from a full config (`cfg.network`, `cfg.env.map_size`); overrides e.g. in_channels=2."""
        return cls(**{**MixerTrunk.kwargs_from_config(cfg["network"], cfg["env"]["map_size"]), **overrides})

    def describe(self) -> str:
        """The layer list with output shapes and parameter counts, as text (for the README)."""
        shapes = _trace_shapes(self)
        rows = self.trunk.stages() + [(self.head_name, count_parameters(self.head))]
        lines = [f"{type(self).__name__} (map_size={self.trunk.map_size})",
                 f"  {'input':<62} {str(shapes[0]):>18}"]
        for (text, n), shape in zip(rows, shapes[1:]):
            lines.append(f"  {text:<62} {str(shape):>18}  {n:>7} params")
        lines.append(f"  total {count_parameters(self)} parameters")
        return "\n".join(lines)


def _trace_shapes(net: _MixerNet) -> list[tuple[int, ...]]:
    """Per-sample output shape after each stage of `net`, from a forward pass on one zero map."""
    t = net.trunk
    with torch.no_grad():
        x = torch.zeros(1, t.in_channels, t.map_size, t.map_size)
        shapes = [tuple(x.shape[1:])]
        for m in t.convs:
            x = m(x)
            if isinstance(m, nn.Conv2d):
                shapes.append(tuple(x.shape[1:]))
        x = x.flatten(2)
        shapes.append(tuple(x.shape[1:]))
        for cb, tb in zip(t.channel_blocks, t.token_blocks):
            x = cb(x)
            shapes.append(tuple(x.shape[1:]))
            x = x.transpose(1, 2)
            shapes.append(tuple(x.shape[1:]))
            x = tb(x)
            shapes.append(tuple(x.shape[1:]))
            x = x.transpose(1, 2)
        x = t.norm(x.transpose(1, 2)).flatten(1)
        shapes.append(tuple(x.shape[1:]))
        x = F.relu(t.fc(x))
        shapes.append(tuple(x.shape[1:]))
        shapes.append(tuple(net.head(x).shape[1:]) if isinstance(net, Actor) else ())
    return shapes


class Actor(_MixerNet):
    """pi(a | o): categorical over the 4 moves; sampling is the paper's roulette-wheel selection."""

    head_name = f"actor head: linear -> {NUM_ACTIONS} logits"

    def __init__(self, **trunk_kwargs):
        super().__init__(**trunk_kwargs)
        # small head gain (CleanRL): near-uniform initial policy, so early rollouts explore
        self.head = layer_init(nn.Linear(self.trunk.out_dim, NUM_ACTIONS), std=0.01)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.head(self.trunk(obs))             # (B, 4) logits

    def distribution(self, obs: torch.Tensor) -> torch.distributions.Categorical:
        return torch.distributions.Categorical(logits=self(obs))

    @staticmethod
    def log_prob_from_logits(logits: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        # logits (B, 4), actions (B,) int -> (B,); in fp32 whatever autocast made the logits
        return F.log_softmax(logits.float(), dim=-1).gather(-1, actions.long().unsqueeze(-1)).squeeze(-1)

    @staticmethod
    def entropy_from_logits(logits: torch.Tensor) -> torch.Tensor:
        logp = F.log_softmax(logits.float(), dim=-1)  # (B, 4) fp32
        return -(logp.exp() * logp).sum(-1)           # (B,)

    def act(self, obs: torch.Tensor, deterministic: bool = False,
            generator: torch.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Sample (or take the argmax of) an action; returns actions (B,) int64 and their log-probs (B,)."""
        logits = self(obs)                            # (B, 4)
        if deterministic:
            actions = logits.argmax(-1)
        else:
            actions = sample_categorical(F.softmax(logits.float(), -1), generator)
        return actions, self.log_prob_from_logits(logits, actions)

    def evaluate_actions(self, obs: torch.Tensor, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """log pi(a|o) (B,) and entropy (B,) from one forward pass (the PPO update needs both)."""
        logits = self(obs)
        return self.log_prob_from_logits(logits, actions), self.entropy_from_logits(logits)

    def log_prob(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        return self.log_prob_from_logits(self(obs), actions)

    def entropy(self, obs: torch.Tensor) -> torch.Tensor:
        return self.entropy_from_logits(self(obs))


class Critic(_MixerNet):
    """V(o) from one agent's observation (`algo.critic_input: agent`), or V(s) of the team state
    (`team`, in_channels=2: the team map and a constant plane of the fraction of the step limit used;
    see `team_state`)."""

    head_name = "critic head: linear -> 1 value"

    def __init__(self, **trunk_kwargs):
        super().__init__(**trunk_kwargs)
        self.head = layer_init(nn.Linear(self.trunk.out_dim, 1), std=1.0)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.head(self.trunk(obs)).squeeze(-1).float()  # (B,) fp32 whatever autocast did inside


PRIVILEGED_PLANES = 2   # env.privileged_state: the active targets' cells, the map's walls


def team_state(obs: torch.Tensor, time_frac: torch.Tensor, privileged: torch.Tensor | None = None) -> torch.Tensor:
    """The team critic's input (HARL's "EP" state): (B, N, S, S) observations, (B,) time -> (B, 2, S, S),
    or (B, 2 + PRIVILEGED_PLANES, S, S) with the training-time state `privileged` (B, P, S, S) appended
    (algo.critic_privileged; env.privileged_state).

    Channel 0 is the shared timestamp map with every agent's current cell marked 5.5: the agents' maps
    differ only in the marks (docs/rules.md §Observation: own marks are negative, teammates' are 5.5), so their elementwise
    max keeps each map cell's value where no one stands and 5.5 on every agent's cell (N >= 2; with one
    agent its own -4.5 mark stays). Channel 1 is the fraction of the episode's step limit already used,
    constant over the plane, so that the value can know how much of the episode is left."""
    team = obs.amax(1)                                                # (B, S, S)
    plane = time_frac.to(obs.dtype)[:, None, None].expand_as(team)    # (B, S, S)
    state = torch.stack([team, plane], 1)                             # (B, 2, S, S)
    if privileged is None:
        return state
    return torch.cat([state, privileged.to(obs.dtype)], 1)            # (B, 2 + P, S, S)


def critic_channels(team: bool, privileged: bool) -> int:
    """Input planes of the critic: 1 (an agent's map), 2 (team_state) or 2 + PRIVILEGED_PLANES."""
    return (2 + (PRIVILEGED_PLANES if privileged else 0)) if team else 1


def stacked_logits(actors: Sequence[Actor], obs: torch.Tensor) -> torch.Tensor:
    """Every agent's actor on its own observation in one pass: obs (B, N, S, S) -> logits (B, N, 4).

    The same function as `torch.stack([actors[i](obs[:, i]) for i in range(N)], 1)`, computed with
    grouped convolutions (groups = N) and batched matrix products over the N parameter sets, so acting
    and the factor's re-evaluation cost one call per layer, not N. (torch.func.vmap would do this too,
    but it cannot run the channels_last convolutions.) A pure function of the actors' current weights."""
    N = len(actors)
    trunks = [a.trunk for a in actors]
    t0 = trunks[0]
    B = obs.shape[0]
    if obs.dim() != 4 or obs.shape[1] != N:
        raise ValueError(f"stacked_logits: observations must be (B, {N}, S, S), got {tuple(obs.shape)}")
    x = obs.float().contiguous(memory_format=torch.channels_last)                 # (B, N, S, S)
    convs = [[m for m in t.convs if isinstance(m, nn.Conv2d)] for t in trunks]
    for layer in range(len(convs[0])):
        c = convs[0][layer]
        weight = torch.cat([cs[layer].weight for cs in convs])                     # (N*C_out, C_in, k, k)
        bias = torch.cat([cs[layer].bias for cs in convs])                         # (N*C_out,)
        x = F.conv2d(x, weight, bias, c.stride, c.padding, groups=N)               # (B, N*C_out, h, w)
        x = x.relu_() if not torch.is_grad_enabled() else F.relu(x)
    x = x.reshape(B, N, t0.channels, t0.tokens).transpose(0, 1)                    # (N, B, C, 36)

    def ln(v, norms):                                                              # per-agent LayerNorm
        w = torch.stack([n.weight for n in norms])[:, None, None]                  # (N, 1, 1, d)
        b = torch.stack([n.bias for n in norms])[:, None, None]
        return F.layer_norm(v, v.shape[-1:], eps=norms[0].eps) * w + b

    def linear(v, layers):                                                         # (N, B, r, d_in) -> (N, B, r, d_out)
        w = torch.stack([l.weight for l in layers])                                # (N, d_out, d_in)
        b = torch.stack([l.bias for l in layers])                                  # (N, d_out)
        shape = v.shape
        out = torch.baddbmm(b[:, None], v.reshape(N, -1, shape[-1]), w.transpose(1, 2))
        return out.reshape(*shape[:-1], w.shape[1])

    def block(v, blocks):
        h = linear(F.gelu(linear(ln(v, [b.norm for b in blocks]), [b.fc1 for b in blocks])), [b.fc2 for b in blocks])
        return v + h

    for k in range(len(t0.channel_blocks)):
        x = block(x, [t.channel_blocks[k] for t in trunks])                        # (N, B, C, 36)
        x = x.transpose(2, 3)                                                      # (N, B, 36, C)
        x = block(x, [t.token_blocks[k] for t in trunks])
        x = x.transpose(2, 3)
    x = ln(x.transpose(2, 3), [t.norm for t in trunks])                           # (N, B, 36, C)
    x = F.relu(linear(x.reshape(N, B, 1, -1), [t.fc for t in trunks]))            # (N, B, 1, 64)
    logits = linear(x, [a.head for a in actors])                                   # (N, B, 1, 4)
    return logits.reshape(N, B, -1).transpose(0, 1)                                # (B, N, 4)


class GoalActor(nn.Module):
    """pi(goal | candidates) of the goal-level policy (hmasar_ti/policies/goal.py): C candidate goals, each
    FEATURES numbers from kernels/goal_candidates.py, -> C logits.

        candidates               (B, C, F)
        embedding                (B, C, h)   Linear F -> h + ReLU, Linear h -> h + ReLU
        + context                (B, C, h)   + Linear(masked mean of the embeddings): what the other candidates offer
        attention                (B, C, h)   LayerNorm(x + MultiheadAttention(x, x, x)) over the valid candidates
        correction               (B, C)      Linear h -> 1, initialised to zero
        logits                   (B, C)      prior / temperature + correction; -inf at unused slots

    The prior is the candidate's ln(utility / utility of slot 0) under the `belief` planner (feature 0), so
    with the correction at zero the arg-max is the planner's goal and sampling draws goals with
    probability proportional to utility^(1 / temperature): training starts from the planner.
    `prior_logits` False leaves the prior out of the logits (the ablation: the network alone)."""

    def __init__(self, features: int, hidden: int = 64, heads: int = 4, temperature: float = 0.1,
                 prior_logits: bool = True):
        super().__init__()
        if not temperature > 0.0:
            raise ValueError(f"goal.temperature = {temperature!r}; expected a number > 0")
        self.temperature = float(temperature)
        self.prior_logits = bool(prior_logits)
        self.embed = nn.Sequential(layer_init(nn.Linear(features, hidden)), nn.ReLU(),
                                   layer_init(nn.Linear(hidden, hidden)), nn.ReLU())
        self.context = layer_init(nn.Linear(hidden, hidden), std=1.0)
        self.attention = nn.MultiheadAttention(hidden, heads, batch_first=True)
        self.norm = nn.LayerNorm(hidden)
        self.head = nn.Linear(hidden, 1)
        nn.init.zeros_(self.head.weight)   # the untrained policy is the planner
        nn.init.zeros_(self.head.bias)

    @classmethod
    def from_config(cls, cfg) -> "GoalActor":
        from .kernels.goal_candidates import FEATURES
        g = cfg["goal"]
        return cls(FEATURES, int(g["hidden"]), int(g["heads"]), float(g["temperature"]), bool(g["prior_logits"]))

    @staticmethod
    def usable(mask: torch.Tensor) -> torch.Tensor:
        """mask (B, C) bool with slot 0 made valid in rows without any valid candidate (their agent moves at
        random whatever is chosen), so that every row is a proper distribution."""
        return mask | (~mask.any(-1, keepdim=True) & (torch.arange(mask.shape[-1], device=mask.device) == 0))

    def prior(self, feats: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """The planner's logits (B, C): prior / temperature, -inf at unused slots (mask from `usable`)."""
        from .kernels.goal_candidates import F_PRIOR
        return (feats[..., F_PRIOR] / self.temperature).masked_fill(~mask, float("-inf"))

    def forward(self, feats: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        mask = self.usable(mask)
        x = self.embed(feats)                                                   # (B, C, h)
        m = mask.unsqueeze(-1).to(x.dtype)                                      # (B, C, 1)
        ctx = (x * m).sum(1) / m.sum(1).clamp(min=1)                            # (B, h)
        x = x + self.context(ctx).unsqueeze(1)                                  # (B, C, h)
        att, _ = self.attention(x, x, x, key_padding_mask=~mask, need_weights=False)
        x = self.norm(x + att)
        correction = self.head(x).squeeze(-1).float()                           # (B, C)
        if self.prior_logits:
            return self.prior(feats.float(), mask) + correction
        return correction.masked_fill(~mask, float("-inf"))

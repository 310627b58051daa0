"""The MLP-Mixer of Fig. 4: shapes, size, the 6x6 grid, gradients, and the actor's distribution helpers."""
import math

import pytest
import torch

from hmasar_ti import load_config
from hmasar_ti.network import Actor, Critic, MixerTrunk, count_parameters

torch.set_num_threads(1)


def _observation(batch: int, size: int = 60, seed: int = 0) -> torch.Tensor:
    """Maps with every kind of cell of docs/rules.md §Observation: unknown, wall, stale free cells and agent marks."""
    g = torch.Generator().manual_seed(seed)
    kind = torch.randint(0, 3, (batch, size, size), generator=g)
    obs = torch.where(kind == 0, torch.full((), 0.5),
                      torch.where(kind == 1, torch.full((), 1.0), 0.3 * torch.rand(batch, size, size, generator=g)))
    for b in range(batch):
        r, c = (b * 7) % (size - 3), (b * 11) % (size - 3)
        obs[b, r, c], obs[b, r, c + 1], obs[b, r, c + 2] = -4.5, -5.5, -6.5
        obs[b, r + 3, c] = 5.5
    return obs


def test_output_shapes_and_both_input_layouts():
    torch.manual_seed(0)
    actor, critic = Actor(), Critic()
    obs = _observation(5)
    logits, values = actor(obs), critic(obs)
    assert logits.shape == (5, 4) and values.shape == (5,)
    assert logits.dtype == torch.float32 and values.dtype == torch.float32
    # (B, 1, 60, 60) is the same observation with a channel axis
    assert torch.allclose(actor(obs.unsqueeze(1)), logits, atol=1e-6)
    assert torch.allclose(critic(obs.unsqueeze(1)), values, atol=1e-6)
    # samples are independent: the batch does not mix
    assert torch.allclose(actor(obs[2:3]), logits[2:3], atol=1e-5)


def test_parameter_count_of_the_defaults():
    # conv 3x3 1->8: 9*8+8 = 80; conv 2x2 8->32: 4*8*32+32 = 1056; conv 5x5 32->32: 25*32*32+32 = 25632
    # channel block: LayerNorm(36) 72 + 36*64+64 + 64*36+36 = 4780
    # token block: LayerNorm(32) 64 + 32*64+64 + 64*32+32 = 4256; final LayerNorm(32): 64
    # linear 1152->64: 1152*64+64 = 73792; trunk = 109660
    trunk = 80 + 1056 + 25632 + 4780 + 4256 + 64 + 73792
    assert count_parameters(MixerTrunk()) == trunk == 109660
    assert count_parameters(Actor()) == trunk + 64 * 4 + 4 == 109920
    assert count_parameters(Critic()) == trunk + 64 + 1 == 109725
    for net in (Actor(), Critic()):
        assert 50_000 <= count_parameters(net) <= 200_000


def test_conv_stack_reaches_6x6_and_other_sizes():
    trunk = MixerTrunk()
    seen = {}
    trunk.convs.register_forward_hook(lambda m, i, o: seen.update(conv=o.shape))  # returns None: output kept
    trunk(_observation(3))
    assert seen["conv"] == (3, 32, 6, 6)
    assert trunk.grid == 6 and trunk.tokens == 36
    small = Actor(map_size=20)          # 20 / 10 -> a 2x2 grid, 4 tokens
    assert small.trunk.tokens == 4 and small(_observation(2, size=20)).shape == (2, 4)
    for bad in (55, 64, 5):
        with pytest.raises(ValueError, match="multiple of 10"):
            MixerTrunk(map_size=bad)
    with pytest.raises(ValueError, match=r"\(B, 60, 60\)"):
        Actor()(torch.zeros(2, 40, 40))
    with pytest.raises(ValueError, match=r"\(B, 60, 60\)"):
        Actor()(torch.zeros(2, 2, 60, 60))
    with pytest.raises(ValueError, match="conv_channels"):
        MixerTrunk(conv_channels=(8, 32))


def test_gradient_reaches_every_parameter():
    torch.manual_seed(1)
    for net in (Actor(), Critic()):
        out = net(_observation(4))
        loss = (out * torch.randn_like(out)).sum()
        loss.backward()
        for name, p in net.named_parameters():
            assert p.grad is not None and torch.isfinite(p.grad).all(), name
            assert p.grad.abs().sum() > 0, f"no gradient reaches {name}"


def test_a_single_cell_changes_the_output():
    # position marks are one cell wide; the full-resolution 3x3 layer must not lose them
    torch.manual_seed(2)
    actor = Actor()
    obs = _observation(1)
    moved = obs.clone()
    moved[0, 30, 30] = -4.5
    assert not torch.allclose(actor(obs), actor(moved))


def test_actor_distribution_helpers_match_categorical():
    torch.manual_seed(3)
    actor = Actor()
    with torch.no_grad():
        actor.head.weight.mul_(300.0)   # a peaked policy, so the checks below are not trivially uniform
    obs = _observation(6)
    actions = torch.tensor([0, 1, 2, 3, 1, 0])
    dist = actor.distribution(obs)
    logp, ent = actor.evaluate_actions(obs, actions)
    assert torch.allclose(logp, dist.log_prob(actions), atol=1e-5)
    assert torch.allclose(ent, dist.entropy(), atol=1e-5)
    assert torch.allclose(actor.log_prob(obs, actions), logp) and torch.allclose(actor.entropy(obs), ent)
    greedy, greedy_logp = actor.act(obs, deterministic=True)
    assert torch.equal(greedy, dist.logits.argmax(-1))
    assert torch.allclose(greedy_logp, dist.log_prob(greedy), atol=1e-5)
    a1, _ = actor.act(obs, generator=torch.Generator().manual_seed(7))
    a2, _ = actor.act(obs, generator=torch.Generator().manual_seed(7))
    assert torch.equal(a1, a2) and a1.dtype == torch.int64 and ((a1 >= 0) & (a1 < 4)).all()


def test_sampling_follows_the_probabilities():
    torch.manual_seed(4)
    actor = Actor()
    with torch.no_grad():
        actor.head.weight.zero_()
        actor.head.bias.copy_(torch.log(torch.tensor([0.1, 0.2, 0.3, 0.4])))
    obs = _observation(1).expand(4000, 60, 60)
    actions, logp = actor.act(obs, generator=torch.Generator().manual_seed(0))
    freq = torch.bincount(actions, minlength=4).float() / 4000
    assert torch.allclose(freq, torch.tensor([0.1, 0.2, 0.3, 0.4]), atol=0.03)
    assert torch.allclose(logp.exp(), torch.tensor([0.1, 0.2, 0.3, 0.4])[actions], atol=1e-5)


def test_initial_policy_is_near_uniform():
    torch.manual_seed(5)
    ent = Actor().entropy(_observation(8))
    assert (ent > math.log(4) - 0.01).all()


def test_describe_lists_the_layers():
    actor, critic = Actor(), Critic()
    text = actor.describe()
    for piece in ("conv 3x3, stride 1", "conv 2x2, stride 2", "conv 5x5, stride 5", "(32, 6, 6)",
                  "(32, 36)", "(36, 32)", "channel block", "token block", "(1152,)", "4 logits",
                  f"total {count_parameters(actor)} parameters"):
        assert piece in text, piece
    assert f"total {count_parameters(critic)} parameters" in critic.describe()
    assert "1 value" in critic.describe()


def test_from_config():
    cfg = load_config(overrides=["network.conv_channels=[4, 16, 24]", "network.head_hidden=32"])
    actor, critic = Actor.from_config(cfg), Critic.from_config(cfg)
    assert actor.trunk.channels == 24 and actor.trunk.out_dim == 32
    assert actor(_observation(2)).shape == (2, 4) and critic(_observation(2)).shape == (2,)
    assert "(24, 6, 6)" in actor.describe()


def test_sample_categorical_follows_the_probabilities_and_the_generator():
    import torch

    from hmasar_ti.network import sample_categorical
    probs = torch.tensor([[0.1, 0.2, 0.3, 0.4]]).expand(40000, 4).contiguous()
    freq = torch.bincount(sample_categorical(probs, torch.Generator().manual_seed(1)), minlength=4) / 40000
    assert torch.allclose(freq, probs[0], atol=0.01)
    a = sample_categorical(probs[:100], torch.Generator().manual_seed(5))
    b = sample_categorical(probs[:100], torch.Generator().manual_seed(5))
    assert torch.equal(a, b) and a.shape == (100,)
    assert (sample_categorical(torch.tensor([[0.0, 0.0, 1.0, 0.0]]).expand(50, 4)) == 2).all()


def test_stacked_logits_equal_the_loop_of_actors():
    from hmasar_ti.network import stacked_logits
    torch.manual_seed(0)
    actors = [Actor(map_size=20) for _ in range(3)]
    for a in actors:                       # weights away from the init so every agent differs
        for p in a.parameters():
            p.data.add_(0.05 * torch.randn_like(p))
    obs = torch.rand(5, 3, 20, 20)
    with torch.no_grad():
        loop = torch.stack([actors[i](obs[:, i]) for i in range(3)], 1)
        stacked = stacked_logits(actors, obs)
    assert stacked.shape == (5, 3, 4)
    assert torch.allclose(stacked, loop, atol=1e-5), (stacked - loop).abs().max()
    with pytest.raises(ValueError, match="observations must be"):
        stacked_logits(actors, obs[:, :2])


def test_team_state_marks_every_agent_and_the_time():
    from hmasar_ti.network import team_state
    obs = torch.full((1, 2, 10, 10), 0.2)
    obs[0, 0, 1, 1], obs[0, 0, 1, 2], obs[0, 1, 1, 1] = -4.5, -5.5, 5.5   # agent 0 at (1,1), its trail (1,2)
    obs[0, 1, 7, 7], obs[0, 0, 7, 7] = -4.5, 5.5                          # agent 1 at (7,7)
    s = team_state(obs, torch.tensor([0.25]))
    assert s.shape == (1, 2, 10, 10)
    assert s[0, 0, 1, 1] == 5.5 and s[0, 0, 7, 7] == 5.5 and s[0, 0, 1, 2] == pytest.approx(0.2)
    assert torch.all(s[0, 1] == 0.25)
    critic = Critic(map_size=10, in_channels=2)
    assert critic(s).shape == (1,)
    with pytest.raises(ValueError, match=r"\(B, 2, 10, 10\)"):
        critic(obs[:, 0])

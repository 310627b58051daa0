"""The step-limit curriculum of eqs. 3-4."""
import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from hmasar_ti import load_config
from hmasar_ti.curriculum import Curriculum


def test_steps_up_exactly_when_patience_runs_out():
    cur = Curriculum(e_min=10, e_max=250, patience=3)
    assert cur.e == 10
    assert cur.record(1.0) is False                   # first iteration: the best so far, M = 0
    for m in (1, 2):
        assert cur.record(0.5) is False and cur.stale == m and cur.e == 10
    assert cur.record(0.5) is True                    # M reaches 3 = patience
    assert cur.e == 20 and cur.stale == 0 and cur.best is None


def test_improvement_restarts_the_count():
    cur = Curriculum(e_min=10, e_max=250, patience=3)
    for r in (1.0, 0.0, 0.0, 2.0, 0.0, 0.0):         # 2.0 beats 1.0: M back to 0
        cur.record(r)
    assert cur.e == 10 and cur.stale == 2 and cur.best == 2.0
    cur.record(2.0)                                   # equal is not an improvement
    assert cur.e == 20


def test_best_is_forgotten_on_a_step_only_when_asked():
    fresh, keep = Curriculum(patience=2), Curriculum(patience=2, reset_best_on_step=False)
    for cur in (fresh, keep):
        for r in (5.0, 1.0, 1.0):
            cur.record(r)
        assert cur.e == 20
        cur.record(-3.0)                              # a much lower reward at the longer limit
    assert fresh.best == -3.0 and fresh.stale == 0
    assert keep.best == 5.0 and keep.stale == 1


def test_stays_at_e_max_then_finishes():
    cur = Curriculum(e_min=10, e_max=25, patience=2)
    seen = []
    for _ in range(3 * 3):                            # each window: one best, then 2 stale iterations
        assert not cur.finished
        cur.record(0.0)
        seen.append(cur.e)
    # 10 -> 20 -> min(30, 25) = 25 after two windows; the third window, spent at 25, finishes
    assert seen == [10, 10, 20, 20, 20, 25, 25, 25, 25]
    assert cur.finished and cur.e == 25
    for _ in range(3):
        assert cur.record(0.0) is False and cur.e == 25 and cur.finished


def test_paper_defaults_take_25_windows():
    cur = Curriculum()                               # e_min 10, e_max 250, patience 200 (§VI)
    for i in range(1, 25 * 201 + 1):
        cur.record(1.0)
        if i == 200:
            assert cur.e == 10                       # M = 199 after 200 iterations
        if i == 201:
            assert cur.e == 20
        assert cur.finished == (i == 25 * 201)
    assert cur.e == 250 and cur.iterations == 25 * 201


def test_step_limit_bounds():
    cur = Curriculum(e_min=10, e_max=250)
    assert cur.step_limit_range() == (6, 14)         # open (5, 15)
    cur.e = 250
    assert cur.step_limit_range() == (246, 249)      # open (245, min(255, 250))
    cur.e = 240
    assert cur.step_limit_range() == (236, 244)      # open (235, 245)
    odd = Curriculum(e_min=5, e_max=20)
    assert odd.step_limit_range() == (3, 7)          # open (2.5, 7.5)
    odd.e = 20
    assert odd.step_limit_range() == (18, 19)        # open (17.5, 20)
    tight = Curriculum(e_min=2, e_max=4)
    tight.e = 4
    assert tight.step_limit_range() == (4, 4)        # open (3, 4) holds no integer: E itself
    one = Curriculum(e_min=1, e_max=10)
    assert one.step_limit_range() == (1, 1)          # open (0.5, 1.5)


@settings(max_examples=200, deadline=None)
@given(st.integers(1, 60), st.integers(0, 400), st.integers(0, 30))
def test_step_limit_range_is_always_valid(e_min, extra, stage):
    cur = Curriculum(e_min=e_min, e_max=e_min + extra)
    cur.e = min(e_min * (stage + 1), cur.e_max)
    lo, hi = cur.step_limit_range()
    assert 1 <= lo <= hi <= cur.e_max
    low, high = cur.e - e_min / 2, min(cur.e + e_min / 2, cur.e_max)
    inside = [n for n in range(math.floor(low), math.ceil(high) + 1) if low < n < high]
    assert (lo, hi) == ((inside[0], inside[-1]) if inside else (cur.e, cur.e))


def test_sampled_limits_cover_the_range():
    cur = Curriculum()
    draws = cur.sample_step_limits(2000, torch.Generator().manual_seed(0))
    assert draws.dtype == torch.int64 and int(draws.min()) == 6 and int(draws.max()) == 14
    assert set(draws.tolist()) == set(range(6, 15))


def test_state_dict_round_trip():
    a = Curriculum(patience=3)
    for r in (1.0, 0.5, 0.5, 0.5, 2.0, 1.0):
        a.record(r)
    b = Curriculum(patience=3)
    b.load_state_dict(a.state_dict())
    assert b.state_dict() == a.state_dict()
    assert (b.e, b.best, b.stale, b.iterations) == (20, 2.0, 1, 6)
    for r in (0.0, 0.0, 3.0, 0.0):
        assert a.record(r) == b.record(r)
    assert a.state_dict() == b.state_dict()
    with pytest.raises(ValueError, match="outside"):
        Curriculum(e_max=10).load_state_dict(a.state_dict())
    with pytest.raises(ValueError, match="enabled"):
        Curriculum(enabled=False).load_state_dict(a.state_dict())


def test_disabled_mode_uses_max_steps():
    cur = Curriculum(enabled=False, max_steps=250, patience=1)
    for r in range(5):
        assert cur.record(-float(r)) is False
        assert cur.step_limit_range() == (250, 250)
    assert not cur.finished
    assert set(cur.sample_step_limits(10).tolist()) == {250}


def test_bad_arguments_and_rewards():
    with pytest.raises(ValueError):
        Curriculum(e_min=20, e_max=10)
    with pytest.raises(ValueError):
        Curriculum(patience=0)
    with pytest.raises(ValueError, match="non-finite"):
        Curriculum().record(float("nan"))


def test_from_config():
    cfg = load_config(overrides=["curriculum.patience=7", "curriculum.enabled=false", "env.max_steps=120"])
    cur = Curriculum.from_config(cfg)
    assert cur.patience == 7 and not cur.enabled and cur.step_limit_range() == (120, 120)
    assert Curriculum.from_config(load_config()).step_limit_range() == (6, 14)


# ---------------------------------------------------------------- the window of finished episodes (R of eqs. 3-4)
def _stage_lengths(cur: Curriculum, returns_per_iteration) -> list[int]:
    """Counted iterations spent in each stage that ended, feeding `observe` one iteration at a time."""
    lengths, start = [], cur.iterations
    for returns in returns_per_iteration:
        if cur.observe(returns):
            lengths.append(cur.iterations - start)
            start = cur.iterations
    return lengths


def test_window_noise_never_advances_before_patience():
    # the size of the noise in models/hct_alpha/metrics.csv at E >= 200: the mean reward of an iteration
    # (2-3 episodes) has std 43.7 around a flat mean, i.e. about 70 per episode
    rng = np.random.default_rng(0)
    cur = Curriculum(patience=200, window=128)
    lengths = _stage_lengths(cur, (rng.normal(0.0, 70.0, 3) for _ in range(20_000)))
    assert lengths, "a flat signal must eventually advance the stage"
    assert min(lengths) >= 201          # the stage's best, then patience counted iterations without a new one


def test_window_reads_a_slow_rise_through_the_noise():
    # a return that rises by 0.05 per episode under the same noise: the window's mean keeps setting new
    # bests, so the stage never advances; one iteration's mean (window 0, the old rule) advances on noise
    def feed(seed):
        rng = np.random.default_rng(seed)
        return ([0.05 * (3 * i + j) + rng.normal(0.0, 70.0) for j in range(3)] for i in range(6000))
    assert _stage_lengths(Curriculum(patience=200, window=128), feed(1)) == []
    assert len(_stage_lengths(Curriculum(patience=200, window=0), feed(1))) >= 1


def test_window_rising_signal_never_advances():
    cur = Curriculum(patience=20, window=32)
    episode = 0
    for _ in range(3000):
        returns = [0.01 * (episode + i) for i in range(3)]
        episode += 3
        assert cur.observe(returns) is False
    assert cur.e == 10 and cur.stale == 0


def test_window_plateau_advances_after_exactly_patience_counted_iterations():
    patience, window, per_iteration = 7, 12, 3
    cur = Curriculum(patience=patience, window=window)
    fill = window // per_iteration                    # iterations until the window is full: not counted
    for i in range(1, fill):
        assert cur.observe([1.0] * per_iteration) is False and cur.iterations == 0
    assert cur.observe([1.0] * per_iteration) is False and cur.iterations == 1 and cur.stale == 0  # the stage's best
    for m in range(1, patience):
        assert cur.observe([1.0] * per_iteration) is False and cur.stale == m
    assert cur.observe([1.0] * per_iteration) is True and cur.e == 20        # counted iteration patience + 1
    assert len(cur.returns) == 0                      # the next stage measures R on its own episodes
    assert cur.observe([1.0] * per_iteration) is False and cur.iterations == patience + 1


def test_window_iterations_without_episodes_do_not_fill_it():
    cur = Curriculum(patience=2, window=4)
    assert cur.observe([]) is False and cur.iterations == 0
    cur.observe([1.0, 2.0, 3.0, 4.0])
    assert cur.iterations == 1 and cur.best == pytest.approx(2.5)
    cur.observe([10.0])                                # the window slides: R = mean(2, 3, 4, 10)
    assert cur.best == pytest.approx(4.75) and cur.window_mean == pytest.approx(4.75)


def test_window_survives_resume():
    rng = np.random.default_rng(3)
    feed = [list(rng.normal(0.0, 1.0, 2)) for _ in range(400)]
    a = Curriculum(patience=5, window=16)
    for r in feed[:37]:
        a.observe(r)
    b = Curriculum(patience=5, window=16)
    b.load_state_dict(a.state_dict())
    assert list(b.returns) == list(a.returns) and b.window_mean == a.window_mean
    for r in feed[37:]:
        assert a.observe(r) == b.observe(r)
    assert a.state_dict() == b.state_dict()


def test_negative_window_is_refused():
    with pytest.raises(ValueError, match="window"):
        Curriculum(window=-1)


def test_e_start_begins_further_on_and_is_checked():
    cur = Curriculum(e_min=10, e_max=250, e_start=200, patience=1, window=1)
    assert cur.e == 200 and cur.step_limit_range() == (196, 204)
    cur.observe([1.0])
    assert cur.observe([1.0]) is True and cur.e == 210
    with pytest.raises(ValueError, match="e_start=5"):
        Curriculum(e_min=10, e_max=250, e_start=5)

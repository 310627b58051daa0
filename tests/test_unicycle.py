"""kernels.unicycle against analytic values and a plain-Python reference (floats, math module)."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hmasar_ti.export import cell_centre, trajectory_rows
from hmasar_ti.robot import RobotError, load_robot
from hmasar_ti.robot_tracker import RobotTracker, summarize_episodes, unicycle_step


@pytest.fixture(scope="module")
def U():
    from hmasar_ti.runtime import init_taichi
    init_taichi("cpu")
    from hmasar_ti.kernels import unicycle
    return unicycle


# ---------------------------------------------------------------- plain-Python reference
MOVES = {0: (-1, 0), 1: (1, 0), 2: (0, -1), 3: (0, 1)}           # grid actions
MOVE_HEADING = {(-1, 0): 1, (1, 0): 3, (0, -1): 2, (0, 1): 0}     # (drow, dcol) -> heading code


def burger_limits(**kw) -> dict:
    lim = dict(v=0.22, w=0.22 / 0.08, acc=2.5, alpha=3.2, half=0.08, cell=0.25, period=3.5, dt=0.01,
               v_clamp=0.22, w_clamp=2.84, wheel_clamp=0.22, replay=1.0)
    lim.update(kw)
    return lim


def limits_tensor(lim: dict) -> torch.Tensor:
    order = ("v", "w", "acc", "alpha", "half", "cell", "period", "dt", "v_clamp", "w_clamp", "wheel_clamp", "replay")
    return torch.tensor([lim[k] for k in order], dtype=torch.float32)


def ref_segment(d, w, a):
    if d <= 0:
        return 0.0, 0.0, 0.0, 0.0
    if d * a >= w * w:
        ta = w / a
        return d / w + w / a, w, ta, d / w - ta
    ta = math.sqrt(d / a)
    return 2 * ta, a * ta, ta, 0.0


def ref_vel(s, seg, a):
    t, peak, ta, tc = seg
    if not 0 <= s < t:
        return 0.0
    if s < ta:
        return min(a * s, peak)
    if s < ta + tc:
        return peak
    return min(a * (t - s), peak)


def ref_step(prev, new, heading, lim):
    """(dict of outputs, new heading) for one step, in float64."""
    dr, dc = new[0] - prev[0], new[1] - prev[1]
    res = dict(duration=0.0, feasible=1.0, peak_v=0.0, peak_w=0.0, peak_wheel=0.0, turn=0, pos_err=0.0,
               head_err=0.0, kind=0, t_rot=0.0, t_lin=0.0)
    if (dr, dc) == (0, 0):
        return res, heading
    if abs(dr) + abs(dc) != 1:
        res.update(feasible=0.0, kind=-1)
        return res, heading
    h1 = MOVE_HEADING[(dr, dc)]
    turn = {0: 0, 1: 1, 2: 2, 3: -1}[(h1 - heading) % 4]
    sgn = -1.0 if turn < 0 else 1.0
    rot = ref_segment(abs(turn) * math.pi / 2, lim["w"], lim["alpha"])
    lin = ref_segment(lim["cell"], lim["v"], lim["acc"])
    duration = rot[0] + lin[0]
    res.update(duration=duration, feasible=float(duration <= lim["period"] + 1e-6), peak_v=lin[1], peak_w=rot[1],
               peak_wheel=max(lin[1], rot[1] * lim["half"]), turn=turn, kind=1, t_rot=rot[0], t_lin=lin[0])
    if lim["replay"]:
        n = math.ceil(duration / lim["dt"])
        dt = lim["dt"]
        if n > 4096:
            n, dt = 4096, duration / 4096
        theta0 = heading * math.pi / 2
        x = y = th = 0.0
        for k in range(n):
            tm = (k + 0.5) * dt
            v = w = 0.0
            if tm < rot[0]:
                w = sgn * ref_vel(tm, rot, lim["alpha"])
            else:
                v = ref_vel(tm - rot[0], lin, lim["acc"])
            v = min(max(v, -lim["v_clamp"]), lim["v_clamp"])
            w = min(max(w, -lim["w_clamp"]), lim["w_clamp"])
            wr = min(max(v + w * lim["half"], -lim["wheel_clamp"]), lim["wheel_clamp"])
            wl = min(max(v - w * lim["half"], -lim["wheel_clamp"]), lim["wheel_clamp"])
            v, w = (wr + wl) / 2, (wr - wl) / (2 * lim["half"])
            x += v * math.cos(theta0 + th) * dt
            y += v * math.sin(theta0 + th) * dt
            th += w * dt
        err = th - sgn * abs(turn) * math.pi / 2
        res.update(pos_err=math.hypot(x - dc * lim["cell"], y + dr * lim["cell"]),
                   head_err=abs(math.atan2(math.sin(err), math.cos(err))))
    return res, h1


def run_one(U, prev, new, heading, lim):
    p = torch.tensor([[prev]], dtype=torch.int32)
    q = torch.tensor([[new]], dtype=torch.int32)
    h = torch.tensor([[heading]], dtype=torch.int32)
    out = unicycle_step(p, q, h, limits_tensor(lim))
    return out[0, 0], int(h[0, 0])


def compare(U, out, ref, rel=2e-5, err_atol=3e-5):
    assert out[U.O_KIND].item() == ref["kind"]
    assert out[U.O_TURN].item() == ref["turn"]
    assert out[U.O_FEASIBLE].item() == ref["feasible"]
    for ch, key in ((U.O_DURATION, "duration"), (U.O_PEAK_V, "peak_v"), (U.O_PEAK_W, "peak_w"),
                    (U.O_PEAK_WHEEL, "peak_wheel"), (U.O_T_ROTATE, "t_rot"), (U.O_T_STRAIGHT, "t_lin")):
        assert out[ch].item() == pytest.approx(ref[key], rel=rel, abs=1e-6), key
    assert out[U.O_POS_ERR].item() == pytest.approx(ref["pos_err"], abs=err_atol)
    assert out[U.O_HEAD_ERR].item() == pytest.approx(ref["head_err"], abs=err_atol)


# ---------------------------------------------------------------- analytic values
def test_straight_cell_burger(U):
    out, h = run_one(U, (5, 5), (4, 5), 1, burger_limits())       # facing north, move up: no turn
    expect = 0.25 / 0.22 + 0.22 / 2.5
    assert expect == pytest.approx(1.22436, abs=1e-5)
    assert out[U.O_DURATION].item() == pytest.approx(expect, rel=1e-6)
    assert out[U.O_T_ROTATE].item() == 0.0 and out[U.O_TURN].item() == 0
    assert out[U.O_PEAK_V].item() == pytest.approx(0.22, rel=1e-6)
    assert out[U.O_PEAK_W].item() == 0.0
    assert out[U.O_PEAK_WHEEL].item() == pytest.approx(0.22, rel=1e-6)
    assert out[U.O_FEASIBLE].item() == 1.0 and h == 1


def test_turn_90_burger_is_triangular(U):
    # north -> east: right turn of 90 deg; pi/2 < 2.75^2 / 3.2, so the omega limit is never reached
    out, h = run_one(U, (5, 5), (5, 6), 1, burger_limits())
    d = math.pi / 2
    assert d < 2.75 ** 2 / 3.2
    assert out[U.O_TURN].item() == -1 and h == 0
    assert out[U.O_T_ROTATE].item() == pytest.approx(2 * math.sqrt(d / 3.2), rel=1e-6)   # 1.4012 s
    assert out[U.O_PEAK_W].item() == pytest.approx(math.sqrt(d * 3.2), rel=1e-6)         # 2.242 rad/s
    assert out[U.O_PEAK_W].item() < 2.75
    assert out[U.O_DURATION].item() == pytest.approx(2 * math.sqrt(d / 3.2) + 0.25 / 0.22 + 0.22 / 2.5, rel=1e-6)


def test_turn_180_burger_is_wheel_limited(U):
    # north -> south: 180 deg, trapezoid at the wheel-limited 0.22 / 0.08 = 2.75 rad/s, not at 2.84 rad/s
    out, h = run_one(U, (5, 5), (6, 5), 1, burger_limits())
    wheel_limited = math.pi / 2.75 + 2.75 / 3.2
    at_spec = math.pi / 2.84 + 2.84 / 3.2
    assert out[U.O_TURN].item() == 2 and h == 3
    assert out[U.O_T_ROTATE].item() == pytest.approx(wheel_limited, rel=1e-6)             # 2.0018 s
    assert abs(out[U.O_T_ROTATE].item() - at_spec) > 5e-3                                 # 1.9937 s
    assert out[U.O_PEAK_W].item() == pytest.approx(2.75, rel=1e-6)
    assert out[U.O_PEAK_WHEEL].item() == pytest.approx(0.22, rel=1e-6)


def test_waffle_pi_turns_are_trapezoidal_and_wheel_limited(U):
    w = 0.26 / 0.1435                                             # 1.8118 < 1.82 rad/s
    lim = dict(v=0.26, w=w, acc=2.5, alpha=3.2, half=0.1435, cell=0.25, period=3.5, dt=0.01,
               v_clamp=0.26, w_clamp=1.82, wheel_clamp=0.26, replay=1.0)
    for new, quarters in (((5, 4), 1), ((6, 5), 2)):              # north -> west (left 90), north -> south
        out, _ = run_one(U, (5, 5), new, 1, lim)
        d = quarters * math.pi / 2
        assert d >= w * w / 3.2
        assert out[U.O_T_ROTATE].item() == pytest.approx(d / w + w / 3.2, rel=1e-6)
        assert out[U.O_PEAK_W].item() == pytest.approx(w, rel=1e-6)
        assert out[U.O_DURATION].item() == pytest.approx(d / w + w / 3.2 + 0.25 / 0.26 + 0.26 / 2.5, rel=1e-6)
        assert out[U.O_POS_ERR].item() < 1e-4 and out[U.O_HEAD_ERR].item() < 1e-4


def test_short_cell_is_triangular(U):
    lim = burger_limits(cell=0.01)                                # 0.01 < 0.22^2 / 2.5 = 0.01936 m
    out, _ = run_one(U, (5, 5), (4, 5), 1, lim)
    assert out[U.O_DURATION].item() == pytest.approx(2 * math.sqrt(0.01 / 2.5), rel=1e-6)   # 0.1265 s
    assert out[U.O_PEAK_V].item() == pytest.approx(math.sqrt(0.01 * 2.5), rel=1e-6)         # 0.158 m/s
    assert out[U.O_PEAK_V].item() < 0.22
    assert out[U.O_POS_ERR].item() < 2e-3 * 0.01                 # 0.2 % of the cell with dt = 0.01 s


def test_step_period_shorter_than_duration_is_infeasible(U):
    straight = 0.25 / 0.22 + 0.22 / 2.5
    out, _ = run_one(U, (5, 5), (4, 5), 1, burger_limits(period=1.2))
    assert out[U.O_FEASIBLE].item() == 0.0
    out, _ = run_one(U, (5, 5), (4, 5), 1, burger_limits(period=straight + 1e-4))
    assert out[U.O_FEASIBLE].item() == 1.0
    # a 90 degree turn plus a cell (2.63 s) does not fit 2.0 s, a straight cell does
    out, _ = run_one(U, (5, 5), (5, 6), 1, burger_limits(period=2.0))
    assert out[U.O_FEASIBLE].item() == 0.0


def test_stay_and_jump(U):
    out, h = run_one(U, (5, 5), (5, 5), 2, burger_limits(period=0.001))
    assert out[U.O_KIND].item() == 0 and out[U.O_DURATION].item() == 0.0 and out[U.O_FEASIBLE].item() == 1.0
    assert h == 2                                                 # a stay keeps the heading
    out, h = run_one(U, (5, 5), (9, 1), 2, burger_limits())
    assert out[U.O_KIND].item() == -1 and out[U.O_FEASIBLE].item() == 0.0 and out[U.O_DURATION].item() == 0.0
    assert h == 2


def test_euler_replay_ends_at_cell_centre(U):
    E = 16
    prev = torch.full((E, 1, 2), 5, dtype=torch.int32)
    new = prev.clone()
    heading = torch.zeros((E, 1), dtype=torch.int32)
    for i in range(E):
        heading[i, 0] = i // 4
        dr, dc = MOVES[i % 4]
        new[i, 0, 0] += dr
        new[i, 0, 1] += dc
    for dt, tol in ((0.01, 1e-4), (0.05, 2e-3)):
        h = heading.clone()
        out = unicycle_step(prev, new, h, limits_tensor(burger_limits(dt=dt)))
        assert (out[:, 0, U.O_KIND] == 1).all()
        assert out[:, 0, U.O_POS_ERR].max().item() < tol
        assert out[:, 0, U.O_HEAD_ERR].max().item() < tol
    # the replay is not a tautology: commands planned at the spec's 2.84 rad/s are cut by the wheel
    # saturation (2.75 rad/s), and a 180 degree turn then falls short
    lim = burger_limits(w=2.84)
    out, _ = run_one(U, (5, 5), (6, 5), 1, lim)
    ref, _ = ref_step((5, 5), (6, 5), 1, lim)
    assert out[U.O_HEAD_ERR].item() > 0.02
    assert out[U.O_HEAD_ERR].item() == pytest.approx(ref["head_err"], abs=1e-4)
    assert out[U.O_POS_ERR].item() == pytest.approx(ref["pos_err"], abs=1e-4)


def test_kernel_equals_reference_on_random_action_sequences(U):
    rng = np.random.default_rng(7)
    E, N, T, H = 12, 3, 25, 10
    pos = rng.integers(0, H, size=(E, N, 2)).astype(np.int32)
    heading = rng.integers(0, 4, size=(E, N)).astype(np.int32)
    lim = burger_limits(period=2.7)              # 90-degree steps fit, 180-degree steps do not
    lt = limits_tensor(lim)
    h_t = torch.from_numpy(heading.copy())
    ref_h = heading.copy()
    seen = {"kinds": set(), "turns": set(), "feasible": set()}
    for _ in range(T):
        actions = rng.integers(0, 5, size=(E, N))            # 4 = stay
        new = pos.copy()
        for e in range(E):
            for n in range(N):
                if actions[e, n] < 4:
                    dr, dc = MOVES[int(actions[e, n])]
                    r, c = pos[e, n, 0] + dr, pos[e, n, 1] + dc
                    if 0 <= r < H and 0 <= c < H:                # off-grid moves are blocked: the agent stays
                        new[e, n] = (r, c)
        out = unicycle_step(torch.from_numpy(pos), torch.from_numpy(new), h_t, lt)
        for e in range(E):
            for n in range(N):
                ref, ref_h[e, n] = ref_step(tuple(pos[e, n]), tuple(new[e, n]), int(ref_h[e, n]), lim)
                compare(U, out[e, n], ref)
                seen["kinds"].add(ref["kind"]); seen["turns"].add(ref["turn"]); seen["feasible"].add(ref["feasible"])
        assert np.array_equal(h_t.numpy(), ref_h)
        pos = new
    assert seen["kinds"] == {0, 1} and seen["turns"] == {-1, 0, 1, 2} and seen["feasible"] == {0.0, 1.0}


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(v=st.floats(0.05, 1.0), w=st.floats(0.2, 5.0), acc=st.floats(0.1, 5.0), alpha=st.floats(0.2, 10.0),
       half=st.floats(0.05, 0.3), cell=st.floats(0.005, 1.0), period=st.floats(0.1, 6.0),
       dt=st.floats(0.005, 0.05), heading=st.integers(0, 3), action=st.integers(0, 3))
def test_kernel_equals_reference_on_random_limits(U, v, w, acc, alpha, half, cell, period, dt, heading, action):
    lim = dict(v=v, w=w, acc=acc, alpha=alpha, half=half, cell=cell, period=period, dt=dt,
               v_clamp=v, w_clamp=w, wheel_clamp=max(v, w * half), replay=1.0)
    # keep the replay within its tick bound so that both sides use the same dt
    ref0, _ = ref_step((5, 5), (5 + MOVES[action][0], 5 + MOVES[action][1]), heading, dict(lim, replay=0))
    if ref0["duration"] / dt > 4000 or abs(ref0["duration"] - period) < 1e-5:
        return
    new = (5 + MOVES[action][0], 5 + MOVES[action][1])
    out, h = run_one(U, (5, 5), new, heading, lim)
    ref, ref_h = ref_step((5, 5), new, heading, lim)
    assert h == ref_h
    compare(U, out, ref, err_atol=1e-4)


# ---------------------------------------------------------------- tracker and export
def test_tracker_accumulates_like_the_reference(U):
    profile = load_robot("turtlebot3_burger", {"step_period_s": 2.7})
    rng = np.random.default_rng(3)
    E, N, T, H = 6, 2, 30, 8
    # every episode gets its own row: env e starts episode e, and each finished one is followed by the next index
    tracker = RobotTracker(profile, E, N, "cpu", initial_heading="north", num_episodes=E * (T + 1))
    episode = np.arange(E, dtype=np.int32)
    next_episode = E
    lim = burger_limits(period=2.7)
    pos = rng.integers(0, H, size=(E, N, 2)).astype(np.int32)
    ref_h = np.full((E, N), 1)
    cur = {k: np.zeros(E) for k in ("steps", "feasible", "time")}
    tot = {k: 0.0 for k in ("steps", "feasible", "time", "episodes", "agent_steps", "agent_feasible", "turns")}
    agent_cur = {k: np.zeros(E) for k in ("agent_steps", "agent_feasible", "turns")}
    cur_err = np.zeros(E)
    max_err = 0.0
    for t in range(T):
        new = np.clip(pos + rng.integers(-1, 2, size=(E, N, 1)) * np.eye(2, dtype=np.int32)[rng.integers(0, 2, size=(E, N))],
                      0, H - 1).astype(np.int32)
        done = rng.random(E) < 0.15
        tracker.update(torch.from_numpy(pos), torch.from_numpy(new), torch.from_numpy(done), torch.from_numpy(episode))
        for e in range(E):
            durs, oks = [], []
            for n in range(N):
                ref, ref_h[e, n] = ref_step(tuple(pos[e, n]), tuple(new[e, n]), int(ref_h[e, n]), lim)
                durs.append(ref["duration"]); oks.append(ref["feasible"])
                agent_cur["agent_steps"][e] += 1
                agent_cur["agent_feasible"][e] += ref["feasible"]
                agent_cur["turns"][e] += ref["turn"] != 0
                cur_err[e] = max(cur_err[e], ref["pos_err"])
            cur["steps"][e] += 1
            cur["feasible"][e] += min(oks)
            cur["time"][e] += max(durs)
            if done[e]:
                for k in cur:
                    tot[k] += cur[k][e]; cur[k][e] = 0
                for k in agent_cur:
                    tot[k] += agent_cur[k][e]; agent_cur[k][e] = 0
                tot["episodes"] += 1
                max_err = max(max_err, cur_err[e])
                cur_err[e] = 0.0
                ref_h[e] = 1
                episode[e] = next_episode
                next_episode += 1
        assert np.array_equal(tracker.heading.numpy(), ref_h)
        pos = np.where(done[:, None, None], rng.integers(0, H, size=(E, N, 2)), new).astype(np.int32)
    # the finished episodes' rows, in any order of their indices
    finished = (tracker.ep_team[:, U.T_EPISODES] == 1).numpy()
    assert finished.sum() == tot["episodes"] > 0
    s = summarize_episodes(tracker.ep_acc.numpy()[finished], tracker.ep_team.numpy()[finished], profile)
    assert s["episodes"] == tot["episodes"]
    assert s["agent_steps"] == tot["agent_steps"]
    assert s["feasible_share"] == pytest.approx(tot["agent_feasible"] / tot["agent_steps"])
    assert s["team_feasible_share"] == pytest.approx(tot["feasible"] / tot["steps"])
    assert s["mission_time_s"] == pytest.approx(tot["time"] / tot["episodes"], rel=1e-5)
    assert s["mission_time_period_s"] == pytest.approx(tot["steps"] / tot["episodes"] * 2.7)
    assert s["turns"] == pytest.approx(tot["turns"] / tot["episodes"])
    assert s["max_pose_error_m"] == pytest.approx(max_err, abs=3e-5) and s["max_pose_error_m"] < 1e-4
    assert s["max_wheel_mps"] == pytest.approx(0.22, rel=1e-5) and s["jumps"] == 0
    # the lifetime totals hold the finished episodes, the current tallies the running ones
    acc, team = tracker.acc.numpy(), tracker.team.numpy()
    assert acc[..., U.NUM_ACC + U.A_STEPS].sum() == tot["agent_steps"]
    assert team[:, U.NUM_TEAM + U.T_EPISODES].sum() == tot["episodes"]
    assert np.array_equal(acc[..., U.A_STEPS].sum(axis=1), agent_cur["agent_steps"])
    assert np.array_equal(team[:, U.T_STEPS], cur["steps"])
    assert np.array_equal(team[:, U.T_FEASIBLE], cur["feasible"])


def test_tracker_episode_summary_jumps_and_reset(U):
    profile = load_robot("turtlebot3_burger")
    tracker = RobotTracker(profile, 2, 1, "cpu", replay=False, num_episodes=2)
    prev = torch.tensor([[[3, 3]], [[3, 3]]], dtype=torch.int32)
    new = torch.tensor([[[2, 3]], [[7, 7]]], dtype=torch.int32)      # env 1 jumps (e.g. a reset)
    out = tracker.update(prev, new, torch.tensor([True, True]), torch.tensor([0, 1], dtype=torch.int32))
    assert out[1, 0, U.O_KIND].item() == -1 and out[0, 0, U.O_POS_ERR].item() == 0.0   # replay off
    s = tracker.episode_summary()
    assert s["episodes"] == 2 and s["jumps"] == 1 and s["agent_steps"] == 1    # a jump is not a grid step
    assert s["episode_mission_time_s"][0] == pytest.approx(0.25 / 0.22 + 0.22 / 2.5, rel=1e-5)
    assert s["episode_mission_time_s"][1] == 0.0
    assert s["feasible_share"] == 1.0 and s["max_pose_error_m"] == 0.0
    tracker.reset()
    assert not tracker.acc.any() and not tracker.team.any()
    with pytest.raises(RobotError, match=r"episodes \[0, 1\] have not finished"):
        tracker.episode_summary()


def test_trajectory_rows_match_kernel(U):
    profile = load_robot("turtlebot3_burger")
    path = [(5, 5), (4, 5), (4, 6), (4, 6), (4, 5), (5, 5)]         # up, right (90), stay, left (180), down (90)
    rows = trajectory_rows(path, 10, profile, "north", timing="minimal")
    assert rows.shape[1] == 6 and np.all(np.diff(rows[:, 0]) > 0)
    x, y = cell_centre(5, 5, 10, 0.25)
    assert (x, y) == (1.375, 1.125)
    assert rows[-1, 1] == pytest.approx(x, abs=1e-4) and rows[-1, 2] == pytest.approx(y, abs=1e-4)
    assert abs(math.remainder(rows[-1, 3] + math.pi / 2, 2 * math.pi)) < 1e-4   # facing south
    durations = [profile.step_time(q) for q in (0, 1, 2, 1)]
    assert rows[-1, 0] == pytest.approx(sum(math.ceil(d / 0.01) * 0.01 for d in durations), abs=1e-9)
    assert np.abs(rows[:, 4]).max() <= 0.22 + 1e-12 and np.abs(rows[:, 5]).max() <= 2.75 + 1e-9
    timed = trajectory_rows(path, 10, profile, "north", timing="period")
    assert timed[-1, 0] == pytest.approx(5 * 3.5) and len(timed) == 5 * 350 + 1
    assert np.allclose(timed[-1, 1:4], rows[-1, 1:4])

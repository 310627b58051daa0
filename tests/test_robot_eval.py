"""Robot-level evaluation (evaluate.py --robot) and the trajectory / ROS map export (--export)."""
from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest
import torch
from conftest import make_cfg

import evaluate as evaluate_script
from hmasar_ti import load_maps
from hmasar_ti.env import SearchEnv
from hmasar_ti.evaluation import ROBOT_KEYS, evaluate, run_config, run_episodes
from hmasar_ti.export import cell_centre, episode_map
from hmasar_ti.policies import make_policy
from hmasar_ti.robot import RobotError, load_robot
from hmasar_ti.robot_tracker import RobotTracker, summarize_episodes

EPISODES = 6
SMALL = ["eval.maps=generated:6:5", f"eval.episodes={EPISODES}", "eval.max_steps=40", "eval.scenarios=[alpha]",
         "eval.agents=[2]"]
MOVE_HEADING = {(-1, 0): 1, (1, 0): 3, (0, -1): 2, (0, 1): 0}


@pytest.fixture(scope="module")
def maps():
    return load_maps("generated:6:5")


@pytest.fixture(scope="module")
def U():
    from hmasar_ti.runtime import init_taichi
    init_taichi("cpu")
    from hmasar_ti.kernels import unicycle
    return unicycle


def run(maps, name="frontier", *overrides, robot="turtlebot3_burger", record=EPISODES, scenario="alpha"):
    cfg = make_cfg(*SMALL, *overrides)
    run_cfg = run_config(cfg, scenario, 2)
    from hmasar_ti.evaluation import robot_profile
    profile = robot_profile(cfg, robot) if robot else None
    return run_cfg, run_episodes(run_cfg, maps, make_policy(name, run_cfg), name, record=record, robot=profile)


def replay_cells(run_cfg, maps, res, count):
    """(count, max_steps + 1, N, 2) cells per step, from a replay of the logged actions in an env that
    holds finished episodes (as the renderer does): the finished episodes' true last cells."""
    env = SearchEnv(run_cfg, maps, count, seed=run_cfg.eval.seed, device="cpu", keep_final_obs=False,
                    history_len=int(run_cfg.hybrid.window), hold_finished=True)
    env.reset()
    cells = [env.agent_pos.clone()]
    for t in range(int(run_cfg.env.max_steps)):
        env.step(res.actions[:count, t].contiguous())
        cells.append(env.agent_pos.clone())
    return torch.stack(cells, 1).numpy()


def reference_episode(path: np.ndarray, profile) -> dict:
    """Turns, moves and mission time of one episode from its cells (T + 1, N, 2), in plain Python."""
    heading = [1] * path.shape[1]                      # every agent starts facing north
    turns = moves = 0
    time_s = 0.0
    feasible = 0
    for t in range(len(path) - 1):
        slowest = 0.0
        for j in range(path.shape[1]):
            d = tuple(int(x) for x in path[t + 1, j] - path[t, j])
            dur = 0.0
            if d != (0, 0):
                assert d in MOVE_HEADING, f"step {t} of agent {j} is not a grid step: {d}"
                h1 = MOVE_HEADING[d]
                q = {0: 0, 1: 1, 2: 2, 3: 1}[(h1 - heading[j]) % 4]
                turns += q != 0
                moves += 1
                dur = profile.step_time(q)
                heading[j] = h1
            feasible += dur <= profile.step_period_s + 1e-6
            slowest = max(slowest, dur)
        time_s += slowest
    return {"turns": turns, "moves": moves, "time": time_s, "feasible": feasible}


# ---------------------------------------------------------------- the robot columns
def test_robot_columns_have_sane_values(maps):
    run_cfg, res = run(maps, "frontier")
    b = res.robot
    profile = load_robot("turtlebot3_burger")
    assert b["robot"] == "turtlebot3_burger" and b["step_period_s"] == 3.5 and b["jumps"] == 0
    for key in ("feasible_share", "feasible_share_moves", "team_feasible_share"):
        assert 0.0 <= b[key] <= 1.0
    assert b["feasible_share"] == 1.0            # 3.5 s fits the slowest Burger step (3.23 s)
    assert b["mission_time_period_s"] == pytest.approx(res.metrics["ASC"] * 3.5)
    # the team waits for its slowest robot: at least the mean agent's moves at a straight cell each ...
    assert b["moves"] > 0
    assert b["mission_time_s"] >= b["moves"] / 2 * profile.straight_time() - 1e-6
    # ... at most the slowest step every env step, and within the fixed-period time when all fits
    assert b["mission_time_s"] <= res.metrics["ASC"] * profile.worst_step_s + 1e-6
    assert b["mission_time_s"] <= b["mission_time_period_s"]
    assert b["turns"] >= b["u_turns"] >= 0 and b["turns"] > 0
    assert 0.0 <= b["max_pose_error_m"] < 1e-4 and b["max_heading_error_rad"] < 1e-4
    assert len(b["episode_mission_time_s"]) == len(b["episode_turns"]) == EPISODES


def test_positions_and_tallies_match_a_replay_across_auto_resets(maps):
    # 2 environments for 6 episodes: every environment auto-resets twice
    run_cfg, res = run(maps, "coordinated", "eval.num_envs=2")
    replay = replay_cells(run_cfg, maps, res, EPISODES)
    profile = load_robot("turtlebot3_burger")
    total_moves = 0
    for i in range(EPISODES):
        steps = int(res.steps[i])
        logged = res.positions[i, :steps + 1].numpy()
        assert np.array_equal(logged, replay[i, :steps + 1]), f"episode {i}: logged cells differ from the replay"
        ref = reference_episode(logged, profile)
        assert res.robot["episode_turns"][i] == ref["turns"]
        assert res.robot["episode_mission_time_s"][i] == pytest.approx(ref["time"], rel=1e-5)
        total_moves += ref["moves"]
    assert res.robot["moves"] == pytest.approx(total_moves / EPISODES)


def test_share_drops_when_the_period_is_below_the_slowest_step(maps):
    _, fits = run(maps, "frontier")
    _, short = run(maps, "frontier", "robot.step_period_s=2.0")   # a 90 deg turn + a cell takes 2.63 s
    assert fits.robot["feasible_share"] == 1.0 and fits.robot["feasible_share_moves"] == 1.0
    assert short.robot["feasible_share"] < 1.0 and short.robot["feasible_share_moves"] < 1.0
    assert short.robot["team_feasible_share"] <= short.robot["feasible_share"]
    assert short.robot["feasible_share_moves"] <= short.robot["feasible_share"]   # stays always fit
    # the minimal durations do not depend on the period; the fixed-period time does
    assert short.robot["mission_time_s"] == fits.robot["mission_time_s"]
    assert short.robot["mission_time_period_s"] == pytest.approx(fits.metrics["ASC"] * 2.0)
    # below even a straight cell (1.22 s) only stays fit
    _, tiny = run(maps, "frontier", "robot.step_period_s=1.0")
    t = tiny.robot
    assert t["feasible_share_moves"] == 0.0
    assert t["feasible_share"] == pytest.approx(1.0 - t["moves"] * EPISODES / t["agent_steps"])
    assert t["agent_steps"] == 2 * int(tiny.steps.sum())


def test_robot_results_do_not_depend_on_the_batch_size(maps):
    out = [run(maps, "frontier", f"eval.num_envs={n}", record=0)[1] for n in (6, 4, 1)]
    for res in out[1:]:
        assert (res.steps == out[0].steps).all()
        assert res.robot == out[0].robot
    # the robot tracking only reads the simulation: the grid results are the same without it
    plain = run(maps, "frontier", "eval.num_envs=4", robot=None, record=0)[1]
    assert plain.robot is None
    assert (plain.steps == out[0].steps).all() and (plain.found == out[0].found).all()


def test_tracker_keeps_only_recorded_episode_indices(U):
    tracker = RobotTracker(load_robot("turtlebot3_burger"), 2, 1, "cpu", num_episodes=2)
    prev = torch.tensor([[[3, 3]], [[3, 3]]], dtype=torch.int32)
    new = torch.tensor([[[2, 3]], [[3, 4]]], dtype=torch.int32)      # env 0 straight, env 1 a right turn
    tracker.update(prev, new, torch.tensor([True, True]), torch.tensor([1, 7], dtype=torch.int32))
    assert tracker.ep_team[1, U.T_EPISODES] == 1 and tracker.ep_team[0, U.T_EPISODES] == 0
    assert tracker.ep_acc[1, 0, U.A_TURNS] == 0 and tracker.ep_acc[:, :, U.A_TURNS].sum() == 0   # ep 7 dropped
    with pytest.raises(RobotError, match=r"episodes \[0\] have not finished"):
        tracker.episode_summary()
    assert tracker.team[:, U.NUM_TEAM + U.T_EPISODES].sum() == 2      # the lifetime totals hold both
    s = summarize_episodes(tracker.ep_acc[1:].numpy(), tracker.ep_team[1:].numpy(), tracker.profile)
    assert (s["episodes"], s["agent_steps"], s["moves"], s["turns"], s["jumps"]) == (1, 1, 1.0, 0.0, 0)
    assert s["mission_time_s"] == pytest.approx(tracker.profile.straight_time(), rel=1e-5)


# ---------------------------------------------------------------- export
def read_csv(path):
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], np.array(rows[1:], dtype=np.float64)


def test_export_writes_time_ordered_trajectories_and_round_tripping_maps(maps, tmp_path):
    cfg = make_cfg(*SMALL)
    out = tmp_path / "export"
    res = evaluate(cfg, ["frontier"], progress=False, maps=maps, robot="turtlebot3_burger", export_dir=out,
                   export_episodes=2)[0]
    profile = load_robot("turtlebot3_burger")
    assert not list(out.glob("*.tmp")) and not list(out.glob(".*"))
    for i in range(2):
        stem = f"frontier_alpha_2a_ep{i:04d}"
        steps = int(res.steps[i])
        cells = res.positions[i, :steps + 1].numpy()
        meta = json.loads((out / f"{stem}_meta.json").read_text())
        assert meta["steps"] == steps and meta["timing"] == "period" and meta["map"] == f"{stem}_map.yaml"
        for j in range(2):
            header, rows = read_csv(out / f"{stem}_agent{j}.csv")
            assert header == ["t", "x", "y", "theta", "v", "omega"]
            r0, c0 = cells[0, j]
            assert rows[0, 0] == 0.0
            assert tuple(rows[0, 1:3]) == pytest.approx(cell_centre(int(r0), int(c0), 60, 0.25), abs=1e-6)
            assert rows[0, 3] == pytest.approx(math.pi / 2, abs=1e-6)                    # facing north
            assert np.all(np.diff(rows[:, 0]) > 0)                                         # time-ordered
            assert rows[-1, 0] == pytest.approx(steps * 3.5, abs=1e-3)                     # period timing
            r1, c1 = cells[-1, j]
            assert tuple(rows[-1, 1:3]) == pytest.approx(cell_centre(int(r1), int(c1), 60, 0.25), abs=1e-4)
            assert np.abs(rows[:, 4]).max() <= profile.max_linear_velocity_mps + 1e-6
            assert meta["cells"][j] == cells[:, j].tolist()
        # the map: the true grid of episode i, read back by load_maps exactly
        yaml_text = (out / f"{stem}_map.yaml").read_text()
        assert "resolution: 0.25" in yaml_text and "origin: [0.0, 0.0, 0.0]" in yaml_text
        back = load_maps(str(out / f"{stem}_map.yaml"), 60)
        assert np.array_equal(back.walls[0], episode_map(maps, i, 60))
        assert np.array_equal(back.walls[0], maps.walls[i])
    assert not (out / "frontier_alpha_2a_ep0002_map.yaml").exists()


def test_export_without_render_writes_one_episode_and_minimal_timing(maps, tmp_path):
    cfg = make_cfg(*SMALL)
    res = evaluate(cfg, ["rescue"], progress=False, maps=maps, export_dir=tmp_path, export_timing="minimal")[0]
    assert res.robot is None                                     # export alone does not track
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"rescue_alpha_2a_ep0000_{s}" for s in
                                                           ("agent0.csv", "agent1.csv", "map.pgm", "map.yaml",
                                                            "meta.json")]
    _, rows = read_csv(tmp_path / "rescue_alpha_2a_ep0000_agent0.csv")
    assert rows[-1, 0] < int(res.steps[0]) * 3.5                 # stays take no time


def test_cli_robot_columns_json_and_bad_name(maps, tmp_path, capsys):
    args = ["--policy", "frontier", "--no-progress", "--robot", "turtlebot3_waffle_pi", "--out",
            str(tmp_path / "r.json"), *(f"{o}" for o in SMALL), "eval.max_steps=20", "device=cpu"]
    assert evaluate_script.main(args) == 0
    text = capsys.readouterr().out
    assert "Robot turtlebot3_waffle_pi" in text and "Feas%" in text and "T_min s" in text
    entry = json.loads((tmp_path / "r.json").read_text())["results"][0]
    for key in ROBOT_KEYS:
        assert key in entry
    assert entry["robot"]["robot"] == "turtlebot3_waffle_pi" and entry["max_pose_error_m"] >= 0.0
    assert evaluate_script.main(["--policy", "frontier", "--no-progress", "--robot", "turtlebot3_burgr",
                                 *SMALL, "device=cpu"]) == 2
    err = capsys.readouterr().err
    assert "unknown robot profile 'turtlebot3_burgr'" in err and "did you mean 'turtlebot3_burger'" in err
    with pytest.raises(SystemExit):
        evaluate_script.main(["--policy", "frontier", "--export-episodes", "2", *SMALL])

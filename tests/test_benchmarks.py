"""Every benchmark script imports and builds its command line: the scripts are run by hand, not by CI,
so a helper renamed in one of them (as sim_throughput's median_time once was) would otherwise go unnoticed."""
import importlib.util
import sys
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
SCRIPTS = sorted(p for p in BENCHMARKS.glob("*.py") if p.name != "bench_maps.py")


def test_the_benchmark_list_is_not_empty():
    assert len(SCRIPTS) >= 10, [p.name for p in SCRIPTS]


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.stem)
def test_benchmark_imports_and_answers_help(script, monkeypatch, capsys):
    monkeypatch.syspath_prepend(str(BENCHMARKS))       # as when run as `python benchmarks/NAME.py`
    spec = importlib.util.spec_from_file_location(f"benchmark_{script.stem}", script)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert callable(getattr(module, "main", None)), f"{script.name} has no main()"
    monkeypatch.setattr(sys, "argv", [str(script), "--help"])
    with pytest.raises(SystemExit) as stop:
        module.main()
    assert stop.value.code == 0
    assert "usage:" in capsys.readouterr().out


def _load(name):
    spec = importlib.util.spec_from_file_location(f"benchmark_{name}", BENCHMARKS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_paired_difference_reads_old_and_new_rows_and_refuses_other_episodes(tmp_path, capsys):
    import json
    paired = _load("paired_difference")
    steps_a, steps_b = [100, 250, 120, 80], [250, 250, 130, 90]        # 4 maps, one seed
    base = {"scenario": "beta", "agents": 2, "episodes": 4, "seeds": 1, "SR": 0.0, "ASC": 0.0,
            "maps": "m.npz:0:4", "seed": 0, "max_steps": 250}
    new = dict(base, policy="a", episode_steps=steps_a, episode_found=[6, 5, 6, 6],
               episode_success=[True, False, True, True])
    old = dict(base, policy="b", episode_steps=steps_b, episode_found=[4, 5, 6, 6])   # no episode_success
    (tmp_path / "a.json").write_text(json.dumps({"results": [new]}))
    (tmp_path / "b.json").write_text(json.dumps({"results": [old]}))
    assert paired.main([str(tmp_path / "a.json"), str(tmp_path / "b.json")]) == 0
    out = capsys.readouterr().out
    # b's success derived from its steps (ended before the limit): 2 of 4, against a's 3 of 4
    assert "SR: +25.00" in out and "ASC: -42.50" in out and "AFT: +0.50" in out, out
    (tmp_path / "c.json").write_text(json.dumps({"results": [dict(old, seed=1)]}))
    with pytest.raises(SystemExit, match="seed differs"):
        paired.main([str(tmp_path / "a.json"), str(tmp_path / "c.json")])
    with pytest.raises(SystemExit, match="row 1 asked for"):
        paired.main([str(tmp_path / "a.json"), str(tmp_path / "b.json"), "--row-b", "1"])


def _metrics(path, E, iterations=None):
    import csv
    cols = ("iteration", "env_steps", "wall_s", "E", "window_R", "success_rate", "mean_found", "mean_length")
    iterations = iterations or list(range(1, len(E) + 1))
    with open(path / "metrics.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for k, (it, e) in enumerate(zip(iterations, E)):
            w.writerow([it, 2048 * it, 10.0 * it, e, 5.0 + k, 1.0 if k % 4 == 0 else 0.0, 0.5, e - 0.5])


def test_curriculum_progress_reports_the_stage_and_refuses_a_gap(tmp_path, capsys):
    progress = _load("curriculum_progress")
    _metrics(tmp_path, [10] * 6 + [20] * 4)
    assert progress.main([str(tmp_path), "--out", str(tmp_path / "p.png")]) == 0
    out = capsys.readouterr().out
    assert "stage 2 (E = 20, 4 iterations in it), 10 iterations, 20,480 env steps" in out
    assert "success rate of the last 10 iterations 30.0 %" in out     # rows 0, 4, 8 of 10 succeed
    assert (tmp_path / "p.png").stat().st_size > 0
    _metrics(tmp_path, [10] * 4, iterations=[1, 2, 4, 5])
    with pytest.raises(SystemExit, match="row 4 has iteration 4, expected 3"):
        progress.main([str(tmp_path)])


def test_closed_loop_table_pairs_the_loop_with_the_grid_on_the_same_maps():
    table = _load("closed_loop_table")

    def ep(index, success, steps, found, error=None):
        return {"scenario": "beta", "agents": 2, "policy": "hct", "map_index": index, "max_steps": 250,
                "success": success, "steps": steps, "found": found, "targets": 6, "wall_contacts": [1, 2],
                "mission_time_s": 3.5 * steps, "sim_s": 3.5 * steps + 2, "wall_s": 0.1 * (3.5 * steps + 2),
                "error": error}
    episodes = [ep(0, True, 100, 6), ep(2, False, 180, 5), ep(1, True, 0, 0, error="exit status 1"),
                dict(ep(3, True, 50, 6), max_steps=100)]                     # other max_steps: left out
    grid = {"beta/2/hct": {"episode_steps": [90, 120, 250, 70], "episode_found": [6, 6, 4, 6],
                           "episode_success": [True, True, False, True]}}
    rows = table.build_table(episodes, grid, [("beta", 2, "hct"), ("alpha", 2, "hct")], 250)
    r = rows[0]
    assert r["maps"] == 2 and r["map_indices"] == [0, 2]                   # the failed run is not counted
    assert r["loop_SR"] == 50.0 and r["loop_ASC"] == (100 + 250) / 2       # a failure counts max_steps
    assert r["grid_SR"] == 50.0 and r["grid_ASC"] == (90 + 250) / 2        # the grid on maps 0 and 2 only
    assert r["loop_found"] == 5.5 and r["grid_found"] == 5.0 and r["loop_wall_contacts"] == 3.0
    assert (r["both_success"], r["grid_only_success"], r["loop_only_success"]) == (1, 0, 0)
    assert abs(r["wall_per_sim_s"] - 0.1) < 1e-9
    assert r["grid_maps_all"] == 4 and r["grid_SR_all"] == 75.0
    assert rows[1]["maps"] == 0 and "loop_SR" not in rows[1]
    md = table.markdown(rows)
    assert "| beta | 2 | `hct` | 2 | 50 | 50 | 170.0 | 175.0 |" in md and "| alpha | 2 | `hct` | 0 | - |" in md


def test_critic_information_pairs_the_two_critics_and_refuses_other_rollouts(tmp_path, capsys):
    import json

    import yaml
    info = _load("critic_information")

    def run(name, privileged, ev, lengths):
        folder = tmp_path / name
        folder.mkdir()
        (folder / "config.yaml").write_text(yaml.safe_dump({"algo": {"critic_privileged": privileged}}))
        rows = ["iteration,env_steps,mean_length,explained_variance"]
        rows += [f"{i + 1},{(i + 1) * 10},{n},{e}" for i, (e, n) in enumerate(zip(ev, lengths))]
        (folder / "metrics.csv").write_text("\n".join(rows) + "\n")
        return folder

    plain = run("plain", False, [0.2, 0.4, 0.5, 0.6], [100, 110, 90, 95])
    priv = run("priv", True, [0.1, 0.5, 0.8, 0.9], [100, 110, 90, 95])
    out = tmp_path / "info.json"
    assert info.main([str(plain), str(priv), "--block", "2", "--out", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["iterations"] == 4 and data["env_steps"] == 40
    assert [b["iterations"] for b in data["blocks"]] == [[1, 2], [3, 4]]
    assert abs(data["blocks"][1]["paired_difference"] - 0.3) < 1e-9
    assert abs(data["blocks"][0]["explained_variance_plain"] - 0.3) < 1e-9
    other = run("other", True, [0.1, 0.5, 0.8, 0.9], [100, 111, 90, 95])
    with pytest.raises(SystemExit, match="episodes differ"):
        info.main([str(plain), str(other), "--out", str(out)])
    with pytest.raises(SystemExit, match="must have algo.critic_privileged"):
        info.main([str(priv), str(plain), "--out", str(out)])


def test_goal_disagreement_counts_the_rounds_that_leave_the_planner(tmp_path):
    """An untrained goal policy (its correction at zero) never leaves belief's goal, before the spawn or
    after it; one whose head is randomised does, and then picks goals the planner ranks lower (prior feature
    below 0)."""
    import json

    import torch

    from conftest import make_cfg
    from hmasar_ti.checkpoint import export_model, load_checkpoint
    from hmasar_ti.trainer import Trainer
    disagreement = _load("goal_disagreement")
    cfg = make_cfg("algo.name=hct_goal", "env.scenario=beta", "train.num_envs=2", "algo.rollout_steps=4",
                   "train.total_steps=8", "train.progress=false", "curriculum.enabled=false",
                   "maps.source=generated:2:0", "env.max_steps=20")
    Trainer(cfg, tmp_path / "run").run()                                  # one iteration: the critic's warm-up
    zero = tmp_path / "zero.pt"
    export_model(load_checkpoint(tmp_path / "run" / "last.pt"), zero)
    model = torch.load(zero, weights_only=False)
    torch.manual_seed(0)
    for actor in model["policy"]["actors"]:
        actor["head.weight"].normal_(std=3.0)
    moved = tmp_path / "moved.pt"
    torch.save(model, moved)
    out = tmp_path / "gd.json"
    args = ["--maps", "generated:4:1", "--episodes", "4", "--seeds", "2", "--out", str(out)]
    assert disagreement.main([str(zero), str(moved)] + args) == 0
    data = json.loads(out.read_text())
    untrained, randomised = data["results"]
    assert untrained["episode_steps"] == data["belief"]["episode_steps"]           # the planner, step for step
    assert untrained["episodes"] == 8 and untrained["steps_minus_belief"]["mean"] == 0.0
    assert all(p["changed"] == 0 for p in untrained["phases"]) and untrained["phases"][1]["rounds"] > 0
    changed = [p for p in randomised["phases"] if p["changed"]]
    assert changed and all(p["mean_prior_when_changed"] < 0 for p in changed), randomised
    with pytest.raises(SystemExit, match="holds 4 maps"):
        disagreement.main([str(zero), "--maps", "generated:4:1", "--episodes", "5", "--out", str(out)])


def test_goal_counterfactual_branches_replay_belief_and_differ_by_one_decision(tmp_path):
    """Slot 0's branch of every state is `belief`'s own episode, step for step (the copies meet the same
    target walks); other slots' branches change the episode somewhere; a bad --branch-steps is refused."""
    import json

    import numpy as np

    from hmasar_ti.config import CONFIG_DIR, load_config
    from hmasar_ti.evaluation import run_config, run_episodes
    from hmasar_ti.maps import load_maps
    from hmasar_ti.policies import make_policy
    counterfactual = _load("goal_counterfactual")
    cfg = run_config(load_config(CONFIG_DIR / "eval.yaml", ["eval.episodes=6", "eval.seed=0"]),
                     "beta", 2)
    maps = load_maps("generated:6:3", 60)
    belief = run_episodes(cfg, maps, make_policy("belief", cfg, None, hybrid=False), "belief")
    data = counterfactual.collect(cfg, maps, 6, [3, 30], seed=0)
    assert [d["step"] for d in data] == [3, 30]
    for d in data:
        np.testing.assert_array_equal(d["length"][:, 0], belief.steps[d["map"]])
        assert d["valid"][:, 0].all()
        assert (d["length"] == d["length"][:, :1])[~d["valid"]].all()          # an empty slot plays slot 0
    assert any((d["length"][:, 1:] != d["length"][:, :1]).any() for d in data)
    out = tmp_path / "cf.json"
    raw = tmp_path / "cf.npz"
    assert counterfactual.main(["--maps", "generated:6:3", "--episodes", "6", "--branch-steps", "3,30",
                                "--data", str(raw), "--out", str(out)]) == 0
    result = json.loads(out.read_text())
    again = tmp_path / "again.json"
    assert counterfactual.main(["--maps", "generated:6:3", "--episodes", "6", "--branch-steps", "3,30",
                                "--from-data", str(raw), "--out", str(again)]) == 0
    assert json.loads(again.read_text())["phases"] == result["phases"]              # the raw arrays hold it all
    assert result["decisions"] == sum(int(d["valid"][:, 1].sum()) for d in data)
    for p in result["phases"]:
        assert p["hindsight_best_mean"] <= 0 and 0 <= p["share_where_some_slot_beats_slot_0"] <= 1
    with pytest.raises(SystemExit, match="--branch-steps"):
        counterfactual.main(["--maps", "generated:6:3", "--episodes", "6", "--branch-steps", "300",
                             "--out", str(out)])
    np.savez(tmp_path / "other.npz", x=np.zeros(2))
    with pytest.raises(SystemExit, match="not written by --data"):
        counterfactual.main(["--maps", "generated:6:3", "--episodes", "6", "--from-data", str(tmp_path / "other.npz"),
                             "--out", str(out)])

"""evaluate.py and hmasar_ti.evaluation: metrics, batch-size independence, the error cases, outputs."""
import json

import numpy as np
import pytest
import torch
from conftest import ROOT, make_cfg

import evaluate as evaluate_script
from hmasar_ti import load_maps, save_maps
from hmasar_ti.checkpoint import CheckpointError
from hmasar_ti.evaluation import EvaluationError, compute_metrics, evaluate, run_config, run_episodes
from hmasar_ti.maps import MapError
from hmasar_ti.policies import Policy, PolicyError, make_policy
import hmasar_ti.policies as policies

SMALL = ["eval.maps=generated:6:5", "eval.episodes=6", "eval.max_steps=40", "eval.scenarios=[alpha]",
         "eval.agents=[2]"]


@pytest.fixture(scope="module")
def maps():
    return load_maps("generated:6:5")


def test_metrics_against_a_hand_computed_example():
    m = compute_metrics([10, 250, 40], [6, 3, 6], [True, False, True])
    assert m["SR"] == pytest.approx(200 / 3)
    assert m["ASC"] == pytest.approx(100.0)
    assert m["VSC"] == pytest.approx((90 ** 2 + 150 ** 2 + 60 ** 2) / 3)   # population variance: 11400
    assert m["AFT"] == pytest.approx(5.0)
    assert m["VFT"] == pytest.approx(2.0)


@pytest.mark.parametrize("name,hybrid,scenario", [("random", False, "alpha"), ("frontier", False, "beta"),
                                                  ("rescue", False, "alpha"), ("coordinated", False, "beta"),
                                                  ("frontier", True, "alpha")])
def test_results_do_not_depend_on_the_batch_size(maps, name, hybrid, scenario):
    out = []
    for num_envs in (6, 4, 1):
        cfg = make_cfg(*SMALL, f"eval.num_envs={num_envs}", "env.beta_spawn=0.3")
        run_cfg = run_config(cfg, scenario, 2)
        res = run_episodes(run_cfg, maps, make_policy(name, run_cfg, hybrid=hybrid), name, record=6)
        out.append(res)
    ref = out[0]
    assert ref.found.sum() > 0   # something happened
    for res in out[1:]:
        assert (res.steps == ref.steps).all() and (res.found == ref.found).all()
        assert torch.equal(res.actions, ref.actions)   # the very same actions, step by step


def test_evaluation_forces_forbid_and_the_step_limit(maps):
    cfg = make_cfg(*SMALL, "env.collision=reset", "env.max_steps=7")
    run_cfg = run_config(cfg, "beta", 3)
    assert run_cfg.env.collision == "forbid" and run_cfg.env.max_steps == 40 and run_cfg.env.num_agents == 3
    res = run_episodes(run_cfg, maps, make_policy("random", run_cfg), "random")
    assert res.steps.max() == 40 and res.agents == 3


def test_unknown_policy_and_missing_checkpoint_are_errors(maps, tmp_path):
    cfg = make_cfg(*SMALL)
    with pytest.raises(PolicyError, match="unknown policy 'frontierr'"):
        evaluate(cfg, ["frontier", "frontierr"], progress=False, maps=maps)
    with pytest.raises(PolicyError, match="missing.pt.*does not exist"):
        evaluate(cfg, ["hct"], checkpoint=str(tmp_path / "missing.pt"), progress=False, maps=maps)


def test_unreadable_checkpoint_is_a_clear_error(maps, tmp_path):
    ckpt = tmp_path / "model.pt"
    ckpt.write_bytes(b"")
    with pytest.raises(CheckpointError, match="model.pt cannot be read"):
        evaluate(make_cfg(*SMALL), ["hct"], checkpoint=str(ckpt), progress=False, maps=maps)


class FixedLearned(Policy):
    learned = True

    def act(self, env):
        self.actions.fill_(1)
        return self.actions


def test_checkpoint_for_another_agent_count_is_an_error_and_learned_policies_get_the_hybrid(maps, tmp_path,
                                                                                          monkeypatch):
    ckpt = tmp_path / "model.pt"
    ckpt.write_bytes(b"")

    def loader(name, path, cfg):
        p = FixedLearned(cfg)
        p.name, p.num_agents = name, 3
        return p

    monkeypatch.setattr(policies, "load_learned", loader)
    with pytest.raises(PolicyError, match="trained for 3 agents.*has 2"):
        evaluate(make_cfg(*SMALL), ["hct"], checkpoint=str(ckpt), progress=False, maps=maps)
    res = evaluate(make_cfg(*SMALL, "eval.agents=[3]"), ["hct"], checkpoint=str(ckpt), progress=False, maps=maps)
    assert res[0].policy == "hct+hybrid"
    res = evaluate(make_cfg(*SMALL, "eval.agents=[3]"), ["hct"], checkpoint=str(ckpt), hybrid=False,
                   progress=False, maps=maps)
    assert res[0].policy == "hct"


def test_map_set_errors(tmp_path):
    few = load_maps("generated:3:2")
    path = tmp_path / "few.npz"
    save_maps(path, few)
    with pytest.raises(EvaluationError, match="eval.episodes = 6 is larger than the 3 maps.*cycle_maps"):
        evaluate(make_cfg(*SMALL, f"eval.maps={path}"), ["random"], progress=False)
    res = evaluate(make_cfg(*SMALL, f"eval.maps={path}", "eval.cycle_maps=true"), ["random"], progress=False)
    assert res[0].episodes == 6
    with pytest.raises(MapError, match="selects no map"):
        evaluate(make_cfg(*SMALL, f"eval.maps={path}:2:2"), ["random"], progress=False)


def test_command_line_writes_the_table_json_plots_and_renders(tmp_path, capsys):
    out = tmp_path / "res.json"
    rc = evaluate_script.main(["--policy", "frontier,coordinated", "--out", str(out), "--render", "1",
                               "--no-progress", *SMALL[:3], "eval.scenarios=[alpha,beta]", "eval.agents=[2,3]",
                               "eval.episodes=2", "device=cpu"])
    text = capsys.readouterr().out
    assert rc == 0
    assert "Scenario alpha: 2 agents" in text and "Scenario beta: 3 agents" in text and "SR (%)" in text
    data = json.loads(out.read_text())
    rows = data["results"]
    assert len(rows) == 2 * 2 * 2
    for row in rows:
        assert {"policy", "scenario", "agents", "episodes", "SR", "ASC", "VSC", "AFT", "VFT"} <= set(row)
        assert row["episodes"] == 2 and len(row["episode_steps"]) == 2
        ref = compute_metrics(row["episode_steps"], row["episode_found"],
                              [f == 6 for f in row["episode_found"]])
        assert row["ASC"] == pytest.approx(ref["ASC"]) and row["VFT"] == pytest.approx(ref["VFT"])
    assert (tmp_path / "res_alpha_agents.png").is_file() and (tmp_path / "res_beta_agents.png").is_file()
    # --replot draws the same plots from the file alone, the metrics and intervals as stored
    from hmasar_ti.results import read_json
    again = read_json(out)
    assert [(r.policy, r.scenario, r.agents) for r in again] == [(r["policy"], r["scenario"], r["agents"]) for r in rows]
    for r, row in zip(again, rows):
        assert r.metrics["SR"] == row["SR"] and list(r.metrics["ASC_ci"]) == row["ASC_ci"]
        assert r.success.tolist() == row["episode_success"] and r.success.sum() * 100 / 2 == row["SR"]
    assert evaluate_script.main(["--replot", str(out), "--plot", str(tmp_path / "again")]) == 0
    assert (tmp_path / "again_alpha_agents.png").is_file() and (tmp_path / "again_beta_agents.png").is_file()
    bad = tmp_path / "bad.json"
    bad.write_text('{"eval": {}}')
    assert evaluate_script.main(["--replot", str(bad), "--plot", str(tmp_path / "x")]) == 2
    assert f"results file {bad} has no 'results' list" in capsys.readouterr().err
    renders = sorted(p.name for p in (tmp_path / "res_renders").iterdir())
    assert "coordinated_beta_3a_ep0000.gif" in renders and "frontier_alpha_2a_ep0000.png" in renders
    assert len(renders) == 2 * 2 * 2 * 2
    from PIL import Image
    with Image.open(tmp_path / "res_renders" / "frontier_alpha_2a_ep0000.gif") as gif:
        assert gif.n_frames >= min(rows[0]["episode_steps"][0], 40)
    assert not list(tmp_path.glob("*.tmp"))


def test_command_line_errors_exit_with_a_message(capsys, tmp_path):
    assert evaluate_script.main(["--policy", "nope", "--no-progress", *SMALL]) == 2
    assert "unknown policy 'nope'" in capsys.readouterr().err
    assert evaluate_script.main(["--policy", "random", "--no-progress", "eval.agentz=[2]"]) == 2
    assert "unknown config key 'eval.agentz'" in capsys.readouterr().err
    assert evaluate_script.main(["--policy", "hct", "--checkpoint", str(tmp_path / "x.pt"), "--no-progress",
                                 *SMALL]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_eval_yaml_holds_the_papers_protocol():
    from hmasar_ti import load_config
    cfg = load_config(ROOT / "configs" / "eval.yaml")
    ev = cfg.eval
    assert (ev.episodes, ev.max_steps, ev.scenarios, ev.agents) == (250, 250, ["alpha", "beta"], [2])
    assert ev.maps.endswith("dungeon_train.npz:5413:5663")
    assert np.isclose(cfg.hybrid.repeat_count, 3) and cfg.hybrid.window == 10


def test_shipped_model_is_picked_per_team_size(tmp_path):
    from hmasar_ti.checkpoint import default_model_path, missing_model_message, model_candidates
    from hmasar_ti import load_config
    cfg2 = load_config(None, ["env.num_agents=2", "env.scenario=beta"])
    cfg3 = load_config(None, ["env.num_agents=3", "env.scenario=beta"])
    assert [p.parent.name for p in model_candidates("hct", cfg2, tmp_path)] == ["hct_beta_2a", "hct_beta"]
    assert [p.parent.name for p in model_candidates("hct", cfg3, tmp_path)] == ["hct_beta_3a"]
    (tmp_path / "hct_beta").mkdir()
    (tmp_path / "hct_beta" / "model.pt").write_bytes(b"x")
    assert default_model_path("hct", cfg2, tmp_path) == tmp_path / "hct_beta" / "model.pt"
    assert not default_model_path("hct", cfg3, tmp_path).is_file()
    (tmp_path / "hct_beta_3a").mkdir()
    (tmp_path / "hct_beta_3a" / "model.pt").write_bytes(b"x")
    assert default_model_path("hct", cfg3, tmp_path) == tmp_path / "hct_beta_3a" / "model.pt"
    msg = missing_model_message("mappo", cfg3, tmp_path)
    assert "mappo" in msg and "beta" in msg and "3 agents" in msg and "mappo_beta_3a/model.pt" in msg


def test_evaluate_says_which_shipped_model_is_missing():
    from hmasar_ti import load_config
    from hmasar_ti.evaluation import evaluate
    from hmasar_ti.policies import PolicyError
    cfg = load_config(None, ["device=cpu", "eval.maps=generated:2:0", "eval.episodes=2", "eval.agents=[2,7]",
                             "eval.scenarios=[alpha]"])
    seven = load_config(None, ["device=cpu", "eval.maps=generated:2:0", "eval.episodes=2", "eval.agents=[7]",
                               "eval.scenarios=[alpha]"])
    # no team of 7 has a shipped model, whatever models/ holds
    with pytest.raises(PolicyError, match=r"no shipped model for policy 'happo' in scenario alpha with 7 agents"):
        evaluate(seven, ["happo"], progress=False)
    with pytest.raises(PolicyError, match=r"with 7 agents \(looked for .*hct_alpha_7a/model.pt\)"):
        evaluate(cfg, ["hct"], progress=False)     # hct has a 2-agent model; the 7-agent one is missing
    with pytest.raises(PolicyError, match=r"'masac_scratch' in scenario alpha with 7 agents \(looked for "
                                          r".*masac_scratch_alpha_7a/model.pt\)"):
        evaluate(seven, ["masac_scratch"], progress=False)


def test_temperature_sharpens_and_flattens_a_learned_policy(maps):
    """eval.temperature T draws from softmax(logits / T): T = 1 is the default draw bit for bit, T = 0 the
    arg-max, a small T nearly the arg-max and a large T nearly uniform; T < 0 is refused with the key."""
    from hmasar_ti.config import ConfigError
    from hmasar_ti.env import SearchEnv
    from hmasar_ti.policies import LearnedPolicy
    preferred = torch.tensor([2.0, 0.0, 0.0, 0.0])   # softmax: 0.711 on action 0

    def logits_fn(obs):
        return preferred.expand(obs.shape[0], obs.shape[1], 4).clone()

    def argmax_share(temperature, **kw):
        cfg = make_cfg(*SMALL, f"eval.temperature={temperature}")
        env = SearchEnv(cfg, maps, 6, seed=3, device="cpu")
        env.reset()
        policy = LearnedPolicy(cfg, logits_fn, 2, temperature=float(cfg.eval.temperature), **kw)
        policy.reset(env)
        drawn = []
        for _ in range(30):
            actions = policy.act(env).clone()
            drawn.append(actions)
            env.step(actions)
        return torch.stack(drawn)

    default = argmax_share(1.0)
    assert torch.equal(default, argmax_share(1.0, greedy=False))
    share = (default == 0).double().mean().item()
    assert 0.6 < share < 0.82                                  # 360 draws at p = 0.711
    assert (argmax_share(0.0) == 0).all() and (argmax_share(0.05) == 0).all()
    assert (argmax_share(1.0, greedy=True) == 0).all()         # greedy overrides the temperature
    assert (argmax_share(50.0) == 0).double().mean().item() < 0.4   # p = 0.26 at T = 50
    with pytest.raises(ConfigError, match="eval.temperature"):
        make_cfg("eval.temperature=-0.5")
    with pytest.raises(PolicyError, match="temperature"):
        LearnedPolicy(make_cfg(), logits_fn, 2, temperature=-1.0)

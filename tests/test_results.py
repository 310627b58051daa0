"""hmasar_ti.results: the JSON results file (written, read back, old rows without episode_success),
Tables I and II assembled from several files, and the plots against the team size."""
import json

import numpy as np
import pytest
from conftest import make_cfg

from hmasar_ti.evaluation import EvaluationError, RunResult, compute_metrics
from hmasar_ti.intervals import metric_intervals
from hmasar_ti.results import plot_agents, read_json, read_rows, tables_from_files, write_json


def result(policy, success, scenario="alpha", agents=2):
    success = np.asarray(success, dtype=bool)
    steps, found = np.where(success, 100, 250), np.where(success, 6, 3)
    r = RunResult(policy, scenario, agents, len(success), steps, found, success, 1.25)
    r.metrics = compute_metrics(steps, found, success)
    r.metrics.update(metric_intervals(steps, found, success))
    return r


def test_write_json_then_read_json_gives_the_results_back(tmp_path):
    rows = [result("frontier", [True, False, True]), result("rescue", [False, False, True], scenario="beta")]
    path = write_json(rows, tmp_path / "sub" / "res.json", make_cfg("eval.maps=generated:3:1"), {"wall_s": 2.0})
    assert path == tmp_path / "sub" / "res.json" and not list(path.parent.glob("*.tmp"))
    data = json.loads(path.read_text())
    assert data["wall_s"] == 2.0 and data["eval"]["maps"] == "generated:3:1"
    assert data["results"][0]["maps"] == "generated:3:1" and data["results"][0]["max_steps"] == 250
    again = read_json(path)
    for r, back in zip(rows, again):
        assert (back.policy, back.scenario, back.agents, back.episodes, back.seeds) == \
               (r.policy, r.scenario, r.agents, r.episodes, r.seeds)
        assert back.steps.tolist() == r.steps.tolist() and back.success.tolist() == r.success.tolist()
        assert back.metrics["SR"] == r.metrics["SR"] and back.metrics["ASC_ci"] == tuple(r.metrics["ASC_ci"])
    (result_row, raw), _ = read_rows(path)
    assert raw["wall_s"] == 1.25 and result_row.wall_s == 1.25


def test_read_rows_errors_name_the_file_and_old_rows_derive_success(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(EvaluationError, match=f"results file {bad} cannot be read as JSON"):
        read_json(bad)
    bad.write_text('{"eval": {}}')
    with pytest.raises(EvaluationError, match="has no 'results' list"):
        read_json(bad)
    bad.write_text(json.dumps({"results": [{"policy": "a", "scenario": "alpha", "agents": 2}]}))
    with pytest.raises(EvaluationError, match="result 0 lacks episodes, SR, ASC, episode_steps, episode_found"):
        read_json(bad)
    old = tmp_path / "old.json"
    old.write_text(json.dumps({"results": [{"policy": "a", "scenario": "alpha", "agents": 2, "episodes": 3, "SR": 0,
                                            "ASC": 0, "episode_steps": [40, 50, 50], "episode_found": [6, 5, 6],
                                            "max_steps": 50}]}))
    assert read_json(old)[0].success.tolist() == [True, False, False]


def test_tables_from_files_refuses_doubles_and_other_settings(tmp_path):
    cfg = make_cfg("eval.maps=generated:3:1")
    a = write_json([result("frontier", [True] * 3), result("frontier", [True] * 3, agents=3)], tmp_path / "a.json", cfg)
    b = write_json([result("rescue", [False] * 3)], tmp_path / "b.json", cfg)
    got = tables_from_files([a, b])
    assert [(r.policy, r.agents) for r in got] == [("frontier", 2), ("rescue", 2)]
    with pytest.raises(EvaluationError, match=f"frontier in scenario alpha is in both {a} and {a}"):
        tables_from_files([a, a])
    c = write_json([result("rescue", [False] * 3)], tmp_path / "c.json", make_cfg("eval.maps=generated:3:2"))
    with pytest.raises(EvaluationError, match=r"scenario alpha: .*c.json and .*a.json were not evaluated alike "
                                              r"\(maps 'generated:3:2' against 'generated:3:1'\)"):
        tables_from_files([a, c])
    three = write_json([result("frontier", [True] * 3, agents=3)], tmp_path / "three.json", cfg)
    with pytest.raises(EvaluationError, match="holds 2-agent results"):
        tables_from_files([three])


def test_plot_agents_draws_scenarios_with_several_team_sizes(tmp_path):
    rows = [result("frontier", [True, False], agents=n) for n in (2, 3, 5)] + [result("frontier", [True], "beta")]
    written = plot_agents(rows, tmp_path / "figs" / "run")
    assert written == [tmp_path / "figs" / "run_alpha_agents.png"] and written[0].stat().st_size > 0
    assert not list((tmp_path / "figs").glob("*.tmp"))
    assert plot_agents(rows[3:], tmp_path / "none") == []

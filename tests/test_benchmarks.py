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


def _load(name):
    spec = importlib.util.spec_from_file_location(f"benchmark_{name}", BENCHMARKS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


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

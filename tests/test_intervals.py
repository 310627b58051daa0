"""Confidence intervals (hmasar_ti/intervals.py) against values worked out by hand, and --tables / --seeds."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from hmasar_ti.intervals import bootstrap_mean_interval, differs, metric_intervals, wilson_interval


def test_wilson_interval_by_hand():
    # 8 of 10: p = 0.8, z = 1.96: centre = (0.8 + 0.19208) / 1.38416 = 0.71674,
    # half = 1.96 * sqrt(0.016 + 0.0009604) / 1.38416 = 0.18442 -> [53.2, 90.1] %
    lo, hi = wilson_interval(8, 10)
    z = 1.959963984540054
    centre = (0.8 + z * z / 20) / (1 + z * z / 10)
    half = z * math.sqrt(0.8 * 0.2 / 10 + z * z / 400) / (1 + z * z / 10)
    assert lo == pytest.approx(100 * (centre - half)) and hi == pytest.approx(100 * (centre + half))
    assert lo == pytest.approx(49.016, abs=0.01) and hi == pytest.approx(94.331, abs=0.01)
    # all successes: the upper end is 100, the lower one n / (n + z^2)
    lo, hi = wilson_interval(250, 250)
    assert hi == 100.0 and lo == pytest.approx(100 * 250 / (250 + z * z), abs=1e-9)
    assert wilson_interval(0, 250)[0] == 0.0
    with pytest.raises(ValueError, match="successes"):
        wilson_interval(11, 10)


def test_bootstrap_on_a_fixed_sample():
    x = np.arange(1, 101, dtype=float)           # mean 50.5, sd of the mean 2.887
    lo, hi = bootstrap_mean_interval(x, resamples=4000, seed=3)
    assert lo < 50.5 < hi
    # the normal approximation 50.5 +- 1.96 * 28.87 / 10 = [44.84, 56.16]; the bootstrap lies close to it
    assert lo == pytest.approx(44.84, abs=0.6) and hi == pytest.approx(56.16, abs=0.6)
    assert bootstrap_mean_interval(x, resamples=4000, seed=3) == (lo, hi)       # deterministic
    assert bootstrap_mean_interval([7.0] * 20) == (7.0, 7.0)


def test_bootstrap_by_groups_is_wider_when_episodes_of_a_map_agree():
    # 50 maps x 4 seeds: each map's 4 episodes share the map's value, so there are 50 values' worth of
    # information, not 200; resampling maps gives the wider (honest) interval
    rng = np.random.default_rng(0)
    per_map = rng.normal(100, 20, 50)
    values = np.tile(per_map, 4)
    groups = np.tile(np.arange(50), 4)
    naive = bootstrap_mean_interval(values, seed=1)
    grouped = bootstrap_mean_interval(values, groups, seed=1)
    assert (grouped[1] - grouped[0]) > 1.6 * (naive[1] - naive[0])


def test_metric_intervals_and_differs():
    ci = metric_intervals([100, 120, 250], [6, 6, 4], [True, True, False])
    assert set(ci) == {"SR_ci", "ASC_ci", "AFT_ci"}
    assert ci["SR_ci"] == wilson_interval(2, 3)
    assert differs((1, 2), (2.5, 3)) and not differs((1, 2), (1.5, 3))


def test_tables_on_tiny_maps_with_tiny_models(tmp_path, monkeypatch, capsys):
    """--tables runs the planners and every algorithm with a model, both scenarios, and prints the paper's rows."""
    import evaluate as evaluate_script
    from hmasar_ti import checkpoint
    from hmasar_ti.trainer import Trainer
    from test_trainer import room_maps, small_cfg
    from hmasar_ti import load_maps, save_maps

    maps_file = tmp_path / "tiny.npz"
    save_maps(maps_file, load_maps("generated:6:5", 20))
    models = tmp_path / "models"
    for scenario in ("alpha", "beta"):
        cfg = small_cfg("mappo", f"env.scenario={scenario}", "train.total_steps=256", "train.num_envs=8",
                        "algo.rollout_steps=8")
        trainer = Trainer(cfg, tmp_path / f"run_{scenario}", maps=room_maps(4, 0))
        trainer.run()
        trainer.export(models / f"mappo_{scenario}" / "model.pt", "last.pt")
    # the from-scratch regime's rows come from models/<algo>_scratch_<scenario> (here the same tiny network)
    trainer.export(models / "mappo_scratch_beta" / "model.pt", "last.pt")
    # a model for one scenario only enters that scenario's table
    happo = Trainer(small_cfg("happo", "env.scenario=beta", "train.total_steps=256", "train.num_envs=8",
                              "algo.rollout_steps=8"), tmp_path / "run_happo", maps=room_maps(4, 0))
    happo.run()
    happo.export(models / "happo_beta" / "model.pt", "last.pt")
    monkeypatch.setattr(checkpoint, "MODELS_DIR", models)
    out = tmp_path / "tables.json"
    rc = evaluate_script.main(["--tables", "--no-progress", "--seeds", "2", "--out", str(out), "env.map_size=20",
                               f"eval.maps={maps_file}", "eval.episodes=6", "eval.num_envs=6", "eval.max_steps=30"])
    assert rc == 0
    data = json.loads(out.read_text())
    names = {(r["policy"], r["scenario"]) for r in data["results"]}
    for scenario in ("alpha", "beta"):
        for policy in ("frontier", "rescue", "coordinated", "mappo", "mappo+hybrid"):
            assert (policy, scenario) in names
    row = data["results"][0]
    assert row["seeds"] == 2 and row["episodes"] == 12 and len(row["SR_ci"]) == 2
    assert row["SR_ci"][0] <= row["SR"] <= row["SR_ci"][1]
    assert any("hct" in m for m in data["left_out"])          # no hct model in this models folder
    assert ("happo", "beta") in names and ("happo+hybrid", "beta") in names and ("happo", "alpha") not in names
    assert any("'happo' in scenario alpha" in m for m in data["left_out"])
    assert ("mappo_scratch", "beta") in names and ("mappo_scratch+hybrid", "beta") in names
    assert ("mappo_scratch", "alpha") not in names
    assert any("'mappo_scratch' in scenario alpha" in m and "mappo_scratch_alpha" in m for m in data["left_out"])
    printed = capsys.readouterr().out
    printed = printed[printed.index("Table I"):]                  # after Taichi's banner
    beta = printed[printed.index("Table II"):]
    scratch_line = next(line for line in beta.splitlines() if line.startswith("mappo_scratch "))
    assert "MAPPO" in scratch_line and "22.31" in scratch_line    # faces the paper's MAPPO row, like mappo
    # --tables-from assembles the same tables from files, here one per scenario
    files = {}
    for scenario in ("alpha", "beta"):
        files[scenario] = tmp_path / f"{scenario}.json"
        files[scenario].write_text(json.dumps({"results": [r for r in data["results"] if r["scenario"] == scenario]}))
    assert evaluate_script.main(["--tables-from", str(files["alpha"]), str(files["beta"])]) == 0
    assembled = capsys.readouterr().out
    assert assembled.strip() and assembled.strip() == printed.split("\n\nleft out:")[0].strip()
    # the same row twice, or rows of one scenario from different settings, are refused with the files named
    assert evaluate_script.main(["--tables-from", str(files["alpha"]), str(out)]) == 2
    err = capsys.readouterr().err
    assert "in scenario alpha is in both" in err and str(out) in err
    other = [dict(r, seed=7) for r in data["results"] if r["scenario"] == "beta" and r["policy"] == "happo"]
    rest = [r for r in data["results"] if r["scenario"] == "beta" and r["policy"] != "happo"]
    (tmp_path / "happo7.json").write_text(json.dumps({"results": other}))
    (tmp_path / "rest.json").write_text(json.dumps({"results": rest}))
    assert evaluate_script.main(["--tables-from", str(tmp_path / "rest.json"), str(tmp_path / "happo7.json")]) == 2
    assert "not evaluated alike (seed 7 against 0)" in capsys.readouterr().err
    assert all(r["temperature"] == 1.0 for r in data["results"])   # the draw's temperature is kept per row
    (tmp_path / "happo_t.json").write_text(json.dumps({"results": [dict(r, seed=0, temperature=0.5) for r in other]}))
    assert evaluate_script.main(["--tables-from", str(tmp_path / "rest.json"), str(tmp_path / "happo_t.json")]) == 2
    assert "temperature 0.5 against 1.0" in capsys.readouterr().err


def test_tables_refuses_the_flags_it_would_ignore(capsys):
    import evaluate as evaluate_script
    with pytest.raises(SystemExit):
        evaluate_script.main(["--tables", "--no-hybrid", "--render", "2", "--no-progress"])
    err = capsys.readouterr().err
    assert "--tables" in err and "--hybrid/--no-hybrid" in err and "--render" in err


def test_sr_interval_with_seeds_counts_maps_not_episodes():
    from hmasar_ti.intervals import metric_intervals, wilson_interval
    success = [True] * 150 + [False] * 50                  # 50 maps x 4 seeds, 75 %
    groups = list(range(50)) * 4
    grouped = metric_intervals([100] * 200, [6] * 200, success, groups=groups)["SR_ci"]
    assert grouped == pytest.approx(wilson_interval(37.5, 50))
    alone = metric_intervals([100] * 200, [6] * 200, success)["SR_ci"]
    assert grouped[1] - grouped[0] > 1.8 * (alone[1] - alone[0])   # about sqrt(4) times as wide


def test_paired_difference_removes_the_shared_map_difficulty():
    from hmasar_ti.intervals import paired_difference
    rng = np.random.default_rng(3)
    maps, seeds = 50, 4
    difficulty = rng.choice([0.05, 0.85], maps)                    # easy or hard maps, shared by both rows
    groups = np.tile(np.arange(maps), seeds)
    p = np.tile(difficulty, seeds)
    a = (rng.uniform(size=p.size) < p + 0.1).astype(float)         # row a: 10 points better on every map
    b = (rng.uniform(size=p.size) < p).astype(float)
    mean, lo, hi = paired_difference(a, b, groups, resamples=4000)
    assert mean == pytest.approx(a.mean() - b.mean()) and lo < mean < hi
    # each row's own (map-cluster) interval carries the maps' spread; the paired one does not
    wa = bootstrap_mean_interval(a, groups, resamples=4000)
    wb = bootstrap_mean_interval(b, groups, resamples=4000)
    # measured: paired width 0.10 against 0.24 on average for the rows' own (ratio 0.42)
    assert hi - lo < 0.6 * ((wa[1] - wa[0]) + (wb[1] - wb[0])) / 2, (lo, hi, wa, wb)
    assert lo > 0                                                  # the 10-point gain is found
    assert paired_difference(a, a, groups) == (0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="same episodes"):
        paired_difference(a, b[:-1], groups)

"""The run folder: metrics.csv's header and rows, its truncation on resume, curves.png."""
from __future__ import annotations

import csv

from conftest import make_cfg

from hmasar_ti.run_folder import RunFolder

FIELDS = ["iteration", "env_steps", "mean_reward", "success_rate", "E", "grad_norm_actor_0"]


def _row(i: int) -> dict:
    return {"iteration": i, "env_steps": 64 * i, "mean_reward": 0.5 * i, "success_rate": 0.25, "E": 10,
            "grad_norm_actor_0": 1.0 + i, "not_a_field": "ignored"}


def test_start_writes_the_config_and_a_header_and_rows_append(tmp_path):
    folder = RunFolder(tmp_path / "run", FIELDS)
    folder.start(make_cfg())
    assert (tmp_path / "run" / "config.yaml").is_file()
    assert (tmp_path / "run" / "metrics.csv").read_text() == ",".join(FIELDS) + "\n"
    for i in (1, 2):
        folder.append(_row(i))
    with open(tmp_path / "run" / "metrics.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [r["iteration"] for r in rows] == ["1", "2"] and list(rows[0]) == FIELDS


def test_resume_keeps_the_rows_up_to_the_checkpoint_and_drops_a_torn_one(tmp_path):
    folder = RunFolder(tmp_path, FIELDS)
    folder.start(make_cfg())
    for i in (1, 2, 3, 4):
        folder.append(_row(i))
    with open(tmp_path / "metrics.csv", "a") as f:
        f.write("5,320")                            # a row cut short by a kill
    rows = RunFolder(tmp_path, FIELDS).resume(make_cfg(), 3)
    assert [r["iteration"] for r in rows] == [1, 2, 3]
    assert rows[1] == {"iteration": 2, "env_steps": 128, "mean_reward": 1.0, "success_rate": 0.25, "E": 10,
                       "grad_norm_actor_0": 3.0}
    with open(tmp_path / "metrics.csv", newline="") as f:
        assert [r["iteration"] for r in csv.DictReader(f)] == ["1", "2", "3"]
    # a torn last row is dropped even when its iteration is within the checkpoint's
    with open(tmp_path / "metrics.csv", "a") as f:
        f.write("3,192")
    assert [r["iteration"] for r in RunFolder(tmp_path, FIELDS).resume(make_cfg(), 9)] == [1, 2, 3]


def test_resume_without_metrics_starts_them_afresh(tmp_path):
    assert RunFolder(tmp_path, FIELDS).resume(make_cfg(), 7) == []
    assert (tmp_path / "metrics.csv").read_text().splitlines() == [",".join(FIELDS)]
    assert (tmp_path / "config.yaml").is_file()


def test_plot_writes_curves_and_leaves_no_temporary_file(tmp_path):
    folder = RunFolder(tmp_path, FIELDS)
    folder.plot([], "empty")
    assert not (tmp_path / "curves.png").exists()      # nothing to draw
    folder.plot([{k: v for k, v in _row(i).items() if k in FIELDS} for i in (1, 2, 3)], "run (hct, alpha)")
    assert (tmp_path / "curves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["curves.png"]

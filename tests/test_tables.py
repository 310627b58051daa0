"""hmasar_ti.tables: the per-(scenario, agents) tables, Tables I and II beside the paper's rows, the
robot-level table, and the differences the 95 % intervals call real, on results made by hand."""
import numpy as np
from conftest import make_cfg

from hmasar_ti.evaluation import RunResult, compute_metrics
from hmasar_ti.intervals import metric_intervals
from hmasar_ti.tables import PAPER_ROWS, format_paper_tables, format_robot_table, format_tables, real_differences

ROBOT = {"robot": "bot", "cell_size_m": 0.5, "step_period_s": 2.0, "feasible_share": 0.5,
         "feasible_share_moves": None, "team_feasible_share": 0.25, "mission_time_s": 12.34,
         "mission_time_period_s": 40.0, "turns": 1.5, "u_turns": 0.25, "max_pose_error_m": 0.0012,
         "max_heading_error_rad": 0.0}


def result(policy, success, scenario="alpha", agents=2, robot=None, seeds=1):
    """A RunResult whose episodes succeed at step 100 with 6 targets found or end at 250 with 3."""
    success = np.asarray(success, dtype=bool)
    steps, found = np.where(success, 100, 250), np.where(success, 6, 3)
    r = RunResult(policy, scenario, agents, len(success), steps, found, success, 1.0, robot=robot, seeds=seeds)
    r.metrics = compute_metrics(steps, found, success)
    r.metrics.update(metric_intervals(steps, found, success))
    return r


def test_format_tables_lays_out_one_table_per_scenario_and_team_size():
    rows = [result("frontier", [True] * 20), result("coordinated", [False] * 20),
            result("rescue", [True, False] * 10), result("frontier", [True] * 4, scenario="beta", agents=3, seeds=2)]
    text = format_tables(rows, make_cfg())
    alpha, beta = text.split("\n\n")
    lines = alpha.splitlines()
    assert lines[0] == "Scenario alpha: 2 agents, 20 episodes, max 250 steps, seed 0"
    assert lines[1].split() == ["Algorithm", "SR", "(%)", "SR", "95%", "CI", "ASC", "ASC", "95%", "CI", "VSC", "AFT",
                                "VFT"]
    assert lines[2] == "frontier      100.00  [83.9, 100.0]   100.00   [100.0, 100.0]       0.00   6.00   0.00"
    assert lines[4] == "rescue         50.00   [29.9, 70.1]   175.00   [137.5, 212.5]    5625.00   4.50   2.25"
    assert lines[5] == ("differences the 95 % intervals call real: SR: frontier > coordinated, frontier > rescue, "
                        "rescue > coordinated; ASC: frontier < coordinated, frontier < rescue, rescue < coordinated")
    assert beta.splitlines()[0] == "Scenario beta: 3 agents, 4 episodes, max 250 steps, seed 0, 2 seeds per map"
    assert format_tables(rows[3:]).splitlines()[0] == "Scenario beta: 3 agents, 4 episodes, 2 seeds per map"


def test_real_differences_name_only_the_gaps_the_intervals_separate():
    a, b = result("a", [True, False] * 5), result("b", [False, True] * 5)
    assert real_differences([a, b]) == []
    c = result("c", [True] * 40)
    assert real_differences([a, c]) == ["SR: c > a", "ASC: c < a"]
    no_ci = result("d", [False] * 40)
    no_ci.metrics.pop("SR_ci")
    assert real_differences([c, no_ci]) == ["ASC: c < d"]


def test_format_paper_tables_puts_the_papers_rows_beside_ours():
    rows = [result("frontier", [True] * 20), result("coordinated", [False] * 20),
            result("frontier", [True] * 20, scenario="beta", agents=3)]
    text = format_paper_tables(rows, ["hct: no model"])
    table, left_out = text.split("\n\n")
    lines = table.splitlines()
    assert lines[0] == "Table I (scenario alpha): 2 agents, 20 episodes"
    assert lines[2].endswith("   Frontier    23.90   213.26   3.68")
    assert lines[3].rstrip().endswith("3.00")                     # coordinated has no paper row
    no_model = [line for line in lines if line.startswith("(no model)")]
    assert [line.split()[2] for line in no_model] == [p for p in PAPER_ROWS["alpha"] if p != "Frontier"]
    assert lines[-1] == ("differences the 95 % intervals call real: SR: frontier > coordinated; "
                         "ASC: frontier < coordinated")
    assert left_out == "left out: hct: no model"
    assert "Table II" not in text                                 # beta has no 2-agent row
    assert format_paper_tables([result("x", [True] * 3, seeds=3)]).splitlines()[0].endswith("(3 seeds per map)")


def test_robot_table():
    rows = [result("frontier", [True] * 4, robot=dict(ROBOT)), result("rescue", [False] * 4, robot=dict(ROBOT))]
    lines = format_robot_table(rows).splitlines()
    assert lines[0].startswith("Robot bot: cell 0.5 m, step period 2 s; feasible share")
    assert not lines[0].endswith("over the first seed's episodes")
    assert lines[2].split() == ["frontier", "50.00", "n/a", "25.00", "12.3", "40.0", "1.50", "0.25", "1.200"]
    text = format_tables(rows)
    assert text.split("\n\n")[1] == format_robot_table(rows, 9)
    merged = result("frontier", [True] * 4, robot={**ROBOT, "seeds": 1}, seeds=2)
    assert format_robot_table([merged]).splitlines()[0].endswith("; over the first seed's episodes")

"""The evaluation's tables: one per (scenario, agents) laid out like the paper's Tables I and II
(SR and ASC with their 95 % intervals, VSC, AFT, VFT), Tables I and II with the paper's rows beside
ours, the robot-level table, and the differences between rows that the intervals call real."""
from __future__ import annotations

from typing import Sequence

from .config import Config
from .evaluation import RunResult
from .intervals import differs

__all__ = ["PAPER_ROWS", "PAPER_AGENT_POINTS", "PAPER_NAME", "format_paper_tables", "format_tables",
           "format_robot_table", "real_differences"]

# the paper's rows (docs/rules.md §Paper figures): SR (%), ASC, AFT, 2 agents, 250 test maps
PAPER_ROWS = {
    "alpha": {"HMA-SAR": (97.61, 125.91, 5.96), "HAPPO": (82.07, 173.37, 5.62), "HAPPO-NC": (80.48, 177.62, 5.65),
              "MASAC": (76.49, 195.01, 5.57), "MAPPO": (75.70, 188.49, 5.53), "Frontier": (23.90, 213.26, 3.68)},
    "beta": {"HMA-SAR": (80.88, 185.04, 5.68), "HAPPO": (55.78, 213.29, 4.71), "HAPPO-NC": (39.84, 227.97, 5.08),
             "MASAC": (25.90, 239.74, 4.10), "MAPPO": (22.31, 242.33, 4.04), "Frontier": (1.20, 249.57, 0.96)},
}
# the HMA-SAR points of Figs. 8-9 that the paper's text states: agents -> (SR %, ASC)
PAPER_AGENT_POINTS = {"alpha": {2: (97.61, 125.91), 5: (100.0, 81.65)}, "beta": {2: (80.88, 185.04), 5: (99.60, 110.42)}}
# our row -> the paper's row beside it; the from-scratch rows face the same ones (the paper trained from scratch)
PAPER_NAME = {"hct+hybrid": "HMA-SAR", "happo": "HAPPO", "happo_nc": "HAPPO-NC", "masac": "MASAC", "mappo": "MAPPO",
              "frontier": "Frontier", "hct_scratch+hybrid": "HMA-SAR", "happo_scratch": "HAPPO",
              "happo_nc_scratch": "HAPPO-NC", "masac_scratch": "MASAC", "mappo_scratch": "MAPPO"}


def format_paper_tables(results: Sequence[RunResult], missing: Sequence[str] = ()) -> str:
    """Table I (alpha) and Table II (beta): our rows with 95 % intervals, the paper's rows beside them."""
    out = []
    for scenario, title in (("alpha", "Table I (scenario alpha)"), ("beta", "Table II (scenario beta)")):
        rows = [r for r in results if r.scenario == scenario and r.agents == 2]
        if not rows:
            continue
        width = max(14, *(len(r.policy) for r in rows))
        lines = [f"{title}: 2 agents, {rows[0].episodes} episodes" + (f" ({rows[0].seeds} seeds per map)"
                                                                         if rows[0].seeds > 1 else ""),
                 f"{'Algorithm':<{width}}  {'SR (%)':>7}  {'SR 95% CI':>13}  {'ASC':>7}  {'ASC 95% CI':>15}  "
                 f"{'AFT':>5}   {'paper row':<9}  {'SR':>6}  {'ASC':>7}  {'AFT':>5}"]
        for r in rows:
            m = r.metrics
            paper = PAPER_NAME.get(r.policy)
            ref = PAPER_ROWS[scenario].get(paper) if paper else None
            tail = f"   {paper:<9}  {ref[0]:6.2f}  {ref[1]:7.2f}  {ref[2]:5.2f}" if ref else ""
            lines.append(f"{_sr_asc(r, width)}  {m['AFT']:5.2f}{tail}")
        shown = {PAPER_NAME.get(r.policy) for r in rows}
        for paper, ref in PAPER_ROWS[scenario].items():
            if paper not in shown:
                lines.append(f"{'(no model)':<{width}}  {'':>7}  {'':>13}  {'':>7}  {'':>15}  {'':>5}   "
                             f"{paper:<9}  {ref[0]:6.2f}  {ref[1]:7.2f}  {ref[2]:5.2f}")
        lines += _difference_line(rows)
        out.append("\n".join(lines))
    if missing:
        out.append("left out: " + "; ".join(missing))
    return "\n\n".join(out)


def format_tables(results: Sequence[RunResult], cfg: Config | None = None) -> str:
    """One table per (scenario, agents), laid out like the paper's Tables I and II."""
    out = []
    keys = []
    for r in results:
        if (r.scenario, r.agents) not in keys:
            keys.append((r.scenario, r.agents))
    for scenario, agents in keys:
        rows = [r for r in results if r.scenario == scenario and r.agents == agents]
        head = f"Scenario {scenario}: {agents} agents, {rows[0].episodes} episodes"
        if cfg is not None:
            head += f", max {cfg.eval.max_steps} steps, seed {cfg.eval.seed}"
        if rows[0].seeds > 1:
            head += f", {rows[0].seeds} seeds per map"
        width = max(9, *(len(r.policy) for r in rows))
        lines = [head, f"{'Algorithm':<{width}}  {'SR (%)':>7}  {'SR 95% CI':>13}  {'ASC':>7}  {'ASC 95% CI':>15}  "
                       f"{'VSC':>9}  {'AFT':>5}  {'VFT':>5}"]
        for r in rows:
            m = r.metrics
            lines.append(f"{_sr_asc(r, width)}  {m['VSC']:9.2f}  {m['AFT']:5.2f}  {m['VFT']:5.2f}")
        lines += _difference_line(rows)
        out.append("\n".join(lines))
        robot_rows = [r for r in rows if r.robot is not None]
        if robot_rows:
            out.append(format_robot_table(robot_rows, width))
    return "\n\n".join(out)


def _ci(ci, width: int) -> str:
    return f"{'':>{width}}" if ci is None else f"{f'[{ci[0]:.1f}, {ci[1]:.1f}]':>{width}}"


def _sr_asc(r: RunResult, width: int) -> str:
    """A row's name, SR and ASC with their 95 % intervals."""
    m = r.metrics
    return (f"{r.policy:<{width}}  {m['SR']:7.2f}  {_ci(m.get('SR_ci'), 13)}  {m['ASC']:7.2f}  "
            f"{_ci(m.get('ASC_ci'), 15)}")


def _difference_line(rows: Sequence[RunResult]) -> list[str]:
    notes = real_differences(rows)
    return ["differences the 95 % intervals call real: " + "; ".join(notes)] if notes else []


def real_differences(rows: Sequence[RunResult]) -> list[str]:
    """'a > b' for every pair of rows whose SR intervals are apart (higher first), and 'a < b' for ASC
    (fewer steps first): the gaps that are real at 95 % (intervals.differs)."""
    notes = []
    for key, better in (("SR", max), ("ASC", min)):
        pairs = []
        for i, a in enumerate(rows):
            for b in rows[i + 1:]:
                ca, cb = a.metrics.get(f"{key}_ci"), b.metrics.get(f"{key}_ci")
                if ca is not None and cb is not None and differs(ca, cb):
                    hi, lo = (a, b) if better(a.metrics[key], b.metrics[key]) == a.metrics[key] else (b, a)
                    pairs.append(f"{hi.policy} {'>' if key == 'SR' else '<'} {lo.policy}")
        if pairs:
            notes.append(f"{key}: " + ", ".join(pairs))
    return notes


def _pct(x: float | None) -> str:
    return "    n/a" if x is None else f"{100.0 * x:7.2f}"


def format_robot_table(rows: Sequence[RunResult], width: int = 9) -> str:
    """The robot-level table of one (scenario, agents): feasibility, mission times, turns, pose error."""
    first = rows[0].robot
    head = (f"Robot {first['robot']}: cell {first['cell_size_m']:g} m, step period {first['step_period_s']:g} s; "
            f"feasible share of agent steps / moves / team steps (%), mission time at the minimal step "
            f"durations / at the step period (s), turns and U-turns per episode (all agents), largest end-pose error"
            + ("; over the first seed's episodes" if any(r.robot.get("seeds") == 1 and r.seeds > 1 for r in rows)
               else ""))
    lines = [head, f"{'Algorithm':<{width}}  {'Feas%':>7}  {'FeasMv%':>7}  {'Team%':>7}  {'T_min s':>8}  "
                   f"{'T_per s':>8}  {'Turns':>7}  {'U-turns':>7}  {'PoseErr mm':>10}"]
    for r in rows:
        b = r.robot
        lines.append(f"{r.policy:<{width}}  {_pct(b['feasible_share'])}  {_pct(b['feasible_share_moves'])}  "
                     f"{_pct(b['team_feasible_share'])}  {b['mission_time_s']:8.1f}  "
                     f"{b['mission_time_period_s']:8.1f}  {b['turns']:7.2f}  {b['u_turns']:7.2f}  "
                     f"{1000.0 * b['max_pose_error_m']:10.3f}")
    return "\n".join(lines)

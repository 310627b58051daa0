"""The physics check of an evaluation run: every exported episode replayed in MuJoCo, its summary,
table, JSON and picture.

`physics_run(run_cfg, maps, result, count, profile, out_dir)` replays episodes 0..count-1 of
`result` (its recorded cells, `result.positions`) with the plans that the export writes
(`export.team_trajectories`, every agent starting north) and writes into out_dir, with TAG the
export's tag (<policy>_<scenario>_<N>a):

* `TAG_physics.json`: the settings (engine, ramp, timestep, tolerances, profile, cell size, step
  period), per episode and agent the numbers of `replay.AgentStats`, and the run's summary;
* `TAG_ep<i>_physics.png` for the first `pictures` episodes: the map, each agent's planned path
  (dashed) and simulated path (solid), and the places of wall or robot contact (red crosses).

The summary over the run's episodes and agents (`summarize`): largest and mean-of-RMS position and
heading errors, the episodes and agents with a wall contact, contact onsets, time in contact and
deepest penetration, the smallest clearance, robot-robot contacts, the share of steps completed
within the step period without contact, the mean and largest reach lag, and the wall time per
simulated second. `format_physics` prints the summaries as one table.
"""
from __future__ import annotations

import io
import json
import math
from pathlib import Path

import numpy as np

from ..atomic import atomic_write, atomic_write_text
from ..export import episode_map, recorded_cells, team_trajectories
from ..robot import RobotProfile
from .replay import REACH_TOL_M, REACH_TOL_RAD, Plan, simulate
from .tracker import Gains, check_ramp
from .world import TIMESTEP_S

ENGINES = ("mujoco",)


def check_engine(engine: str) -> str:
    if engine not in ENGINES:
        from . import PhysicsError
        raise PhysicsError(f"physics engine {engine!r} is not one of {', '.join(ENGINES)}")
    return engine


def episode_plans(cells: np.ndarray, map_size: int, profile: RobotProfile, timing: str) -> list[Plan]:
    """The export's plan of each agent from an episode's cells ((steps + 1, N, 2))."""
    steps: list = []
    rows = team_trajectories(cells, map_size, profile, timing=timing, steps_out=steps)
    return [Plan(r, s) for r, s in zip(rows, steps)]


def summarize(episodes: list[dict]) -> dict:
    """The run's numbers over episodes (each {"agents": [AgentStats dicts], "sim_s", "wall_s"})."""
    agents = [a for e in episodes for a in e["agents"]]
    if not agents:
        return {"episodes": 0}
    clear = [a["min_clearance_m"] for a in agents if a["min_clearance_m"] is not None]
    lags = [a["max_reach_lag_s"] for a in agents if a["moves"]]
    steps = sum(a["steps"] for a in agents)
    moves = sum(a["moves"] for a in agents)
    sim_s, wall_s = sum(e["sim_s"] for e in episodes), sum(e["wall_s"] for e in episodes)
    return {
        "episodes": len(episodes), "agent_episodes": len(agents),
        "max_pos_err_m": max(a["max_pos_err_m"] for a in agents),
        "mean_rms_pos_err_m": float(np.mean([a["rms_pos_err_m"] for a in agents])),
        "max_rms_pos_err_m": max(a["rms_pos_err_m"] for a in agents),
        "max_head_err_rad": max(a["max_head_err_rad"] for a in agents),
        "mean_rms_head_err_rad": float(np.mean([a["rms_head_err_rad"] for a in agents])),
        "episodes_with_wall_contact": sum(any(a["wall_contacts"] for a in e["agents"]) for e in episodes),
        "agents_with_wall_contact": sum(1 for a in agents if a["wall_contacts"]),
        "wall_contacts": sum(a["wall_contacts"] for a in agents),
        "wall_contact_s": sum(a["wall_contact_s"] for a in agents),
        "max_penetration_m": max(a["max_penetration_m"] for a in agents),
        "min_clearance_m": min(clear) if clear else None,
        "robot_contacts": sum(a["robot_contacts"] for a in agents) // 2,   # each contact counts for both robots
        "robot_contact_s": sum(a["robot_contact_s"] for a in agents) / 2,
        "steps": steps, "steps_completed_share": sum(a["steps_completed"] for a in agents) / steps if steps else 1.0,
        "moves": moves,
        "mean_reach_lag_s": (sum(a["mean_reach_lag_s"] * (a["moves"] - a["moves_unreached"]) for a in agents)
                             / max(1, moves - sum(a["moves_unreached"] for a in agents))),
        "max_reach_lag_s": max(lags) if lags else 0.0,
        "moves_unreached": sum(a["moves_unreached"] for a in agents),
        "sim_s": sim_s, "wall_s": wall_s, "wall_per_sim_s": wall_s / sim_s if sim_s else 0.0,
    }


def _picture(path: Path, grid: np.ndarray, cell: float, plans: list[Plan], sim: dict, title: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    size = grid.shape[0]
    fig, ax = plt.subplots(figsize=(7, 7), dpi=110)
    ax.imshow(grid != 0, cmap="Greys", origin="upper", extent=(0, size * cell, 0, size * cell), vmin=0, vmax=1.6)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    xs, ys = [], []
    for j, plan in enumerate(plans):
        col = colours[j % len(colours)]
        ax.plot(plan.rows[:, 1], plan.rows[:, 2], "--", color=col, lw=1.0, label=f"tb3_{j} plan")
        p = sim["paths"][j]
        ax.plot(p[:, 0], p[:, 1], "-", color=col, lw=1.6, alpha=0.8, label=f"tb3_{j} MuJoCo")
        hit = sim["contacts"][j]
        if hit.any():
            ax.plot(p[hit, 0], p[hit, 1], "x", color="red", ms=5)
        xs += [plan.rows[:, 1].min(), plan.rows[:, 1].max()]
        ys += [plan.rows[:, 2].min(), plan.rows[:, 2].max()]
    pad = 3 * cell
    ax.set_xlim(min(xs) - pad, max(xs) + pad)
    ax.set_ylim(min(ys) - pad, max(ys) + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, loc="upper right")
    buf = io.BytesIO()
    fig.savefig(buf, format="png", bbox_inches="tight")
    plt.close(fig)
    atomic_write(path, lambda f: f.write(buf.getvalue()))


def physics_run(run_cfg, maps, result, count: int, profile: RobotProfile, out_dir, ramp: str = "profile",
                timing: str = "period", engine: str = "mujoco", timestep: float = TIMESTEP_S, pictures: int = 1,
                notice=None) -> dict:
    """Replay episodes 0..count-1 of `result` in the physics engine; writes the JSON and pictures
    (see the module doc) and returns {"policy", "scenario", "agents", "robot", "ramp", "summary", "file"}."""
    check_engine(engine)
    check_ramp(ramp)
    count = min(int(count), result.episodes)
    cells, tag = recorded_cells(result, count, "physics replay")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    size = int(run_cfg.env.map_size)
    episodes = []
    for i in range(count):
        path = cells[i, :int(result.steps[i]) + 1]
        grid = episode_map(maps, i, size)
        plans = episode_plans(path, size, profile, timing)
        sim = simulate(grid, profile, plans, ramp=ramp, timestep=timestep)
        episodes.append({"episode": i, "agents": [a.to_dict() for a in sim["agents"]], "sim_s": sim["sim_s"],
                         "wall_s": sim["wall_s"]})
        if i < pictures:
            _picture(out_dir / f"{tag}_ep{i:04d}_physics.png", grid, profile.cell_size_m, plans, sim,
                     f"{result.policy} {result.scenario} ep {i}: plan (dashed) and MuJoCo ({profile.name}, "
                     f"{profile.cell_size_m:g} m cells, ramp {ramp})")
        if notice is not None and (i + 1) % 10 == 0:
            notice(f"physics {tag}: {i + 1}/{count} episodes")
    summary = summarize(episodes)
    settings = {"engine": engine, "ramp": ramp, "timing": timing, "timestep_s": sim["timestep_s"] if count else timestep,
                "control_dt_s": profile.control_dt_s, "gains": Gains().__dict__, "reach_tol_m": REACH_TOL_M,
                "reach_tol_rad": REACH_TOL_RAD, "robot": profile.name, "cell_size_m": profile.cell_size_m,
                "step_period_s": profile.step_period_s, "profile_physics": dict(profile.physics)}
    out = {"policy": result.policy, "scenario": result.scenario, "agents": result.agents, "robot": profile.name,
           "ramp": ramp, "cell_size_m": profile.cell_size_m, "summary": summary}
    file = out_dir / f"{tag}_physics.json"
    atomic_write_text(file, json.dumps({**out, "settings": settings, "episodes": episodes}, indent=1) + "\n")
    out["file"] = str(file)
    return out


def _fmt(value, spec: str) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return format(value, spec)


def format_physics(runs: list[dict]) -> str:
    """One table row per physics run (the dicts of `physics_run`)."""
    head = (f"{'policy':<14}{'scen':<6}{'robot':<22}{'cell':>5}{'ramp':>8}{'eps':>5}{'maxPos':>8}{'rmsPos':>8}"
            f"{'maxHd':>7}{'wallEp':>7}{'wallN':>6}{'wall_s':>8}{'pen_mm':>7}{'clr_mm':>7}{'rob':>5}"
            f"{'stepOK':>8}{'lag_s':>7}{'x_rt':>7}")
    lines = ["Physics check (MuJoCo): errors in m / rad; wallEp episodes with a wall contact, wallN contact onsets, "
             "wall_s time in contact; stepOK steps done within the period without contact; x_rt simulated s per "
             "wall s", head, "-" * len(head)]
    for r in runs:
        s = r["summary"]
        if not s.get("episodes"):
            continue
        speed = 1.0 / s["wall_per_sim_s"] if s["wall_per_sim_s"] else None
        pen = s["max_penetration_m"] * 1000
        clr = None if s["min_clearance_m"] is None else s["min_clearance_m"] * 1000
        lines.append(f"{r['policy']:<14.14}{r['scenario']:<6}{r['robot']:<22.22}{r['cell_size_m']:>5.2f}{r['ramp']:>8}"
                     f"{s['episodes']:>5}{s['max_pos_err_m']:>8.4f}{s['mean_rms_pos_err_m']:>8.4f}"
                     f"{s['max_head_err_rad']:>7.3f}{s['episodes_with_wall_contact']:>7}{s['wall_contacts']:>6}"
                     f"{s['wall_contact_s']:>8.2f}{pen:>7.2f}{_fmt(clr, '7.1f'):>7}{s['robot_contacts']:>5}"
                     f"{s['steps_completed_share']:>8.3f}{s['mean_reach_lag_s']:>7.3f}{_fmt(speed, '7.1f'):>7}")
    return "\n".join(lines)


__all__ = ["physics_run", "summarize", "format_physics", "episode_plans", "check_engine", "ENGINES"]

"""Results files and plots: the JSON that evaluate.py --out writes (per-episode steps, found and
success beside the metrics and the evaluation setting), reading it back, Tables I and II assembled
from several files, and SR and ASC plotted against the team size (the paper's Figs. 8 and 9)."""
from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Sequence

import numpy as np

from .config import Config
from .evaluation import EvaluationError, RunResult
from .tables import PAPER_AGENT_POINTS

__all__ = ["write_json", "read_rows", "read_json", "tables_from_files", "plot_agents"]


def write_json(results: Sequence[RunResult], path: str | os.PathLike, cfg: Config, extra: dict | None = None) -> Path:
    """{"results": [...], "config": ...} written atomically (tmp file, then os.replace)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    common = {"maps": cfg.eval.maps, "seed": cfg.eval.seed, "max_steps": cfg.eval.max_steps,
              "temperature": cfg.eval.temperature}
    payload = {"results": [r.row(common) for r in results], "eval": cfg.eval.to_dict(), **(extra or {})}
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(payload, indent=1))
    os.replace(tmp, path)
    return path


def read_rows(path: Path) -> list[tuple[RunResult, dict]]:
    """Each result of a file that write_json wrote, with its raw row (which also keeps the evaluation
    setting: maps, seed, max_steps); an EvaluationError names the file and what is wrong."""
    try:
        payload = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise EvaluationError(f"results file {path} cannot be read as JSON ({exc})") from None
    rows = payload.get("results") if isinstance(payload, dict) else None
    if not isinstance(rows, list):
        raise EvaluationError(f"results file {path} has no 'results' list (it was not written by evaluate.py --out)")
    out = []
    for i, row in enumerate(rows):
        missing = [k for k in ("policy", "scenario", "agents", "episodes", "SR", "ASC", "episode_steps",
                               "episode_found") if k not in row]
        if missing:
            raise EvaluationError(f"results file {path}: result {i} lacks {', '.join(missing)}")
        steps, found = np.asarray(row["episode_steps"]), np.asarray(row["episode_found"])
        # files written before episode_success was stored: an episode that ended before the step limit succeeded
        success = np.asarray(row["episode_success"], dtype=bool) if "episode_success" in row else \
            steps < int(row.get("max_steps", 250))
        metrics = {k: (tuple(v) if isinstance(v, list) else v) for k, v in row.items()
                   if k in {"SR", "ASC", "VSC", "AFT", "VFT", "SR_ci", "ASC_ci", "AFT_ci"}}
        out.append((RunResult(row["policy"], row["scenario"], int(row["agents"]), int(row["episodes"]), steps, found,
                              success, float(row.get("wall_s", 0.0)),
                              metrics=metrics, seeds=int(row.get("seeds", 1))), row))
    return out


def read_json(path: str | os.PathLike) -> list[RunResult]:
    """The results of a file that write_json wrote, with their metrics and intervals as stored (for plotting
    them again, or together with another file's); an EvaluationError names the file and what is wrong."""
    return [result for result, _ in read_rows(Path(path))]


def tables_from_files(paths: Sequence[str | os.PathLike]) -> list[RunResult]:
    """The 2-agent rows of results files (evaluate.py --out, e.g. one per model) for format_paper_tables,
    so that Tables I and II can be assembled from evaluations already made. Each (policy, scenario) must
    come from one file, and the rows of a scenario from one setting (maps, seed, step limit, episodes,
    seeds per map); an EvaluationError names the files otherwise."""
    results, source, setting = [], {}, {}
    for path in map(Path, paths):
        for result, row in read_rows(path):
            if result.agents != 2:
                continue
            key = (result.policy, result.scenario)
            if key in source:
                raise EvaluationError(f"{result.policy} in scenario {result.scenario} is in both {source[key]} and "
                                      f"{path}: give one of them")
            source[key] = path
            this = {"maps": row.get("maps"), "seed": row.get("seed"), "max_steps": row.get("max_steps"),
                    "episodes": result.episodes, "seeds": result.seeds,
                    "temperature": row.get("temperature", 1.0)}
            first, first_path = setting.setdefault(result.scenario, (this, path))
            if this != first:
                diff = ", ".join(f"{k} {this[k]!r} against {first[k]!r}" for k in this if this[k] != first[k])
                raise EvaluationError(f"scenario {result.scenario}: {path} and {first_path} were not evaluated alike "
                                      f"({diff}); a table's rows must share maps, seed, step limit, episodes "
                                      f"and temperature")
            results.append(result)
    if not results:
        raise EvaluationError(f"none of {', '.join(map(str, paths))} holds 2-agent results")
    return results


def plot_agents(results: Sequence[RunResult], prefix: str | os.PathLike) -> list[Path]:
    """Per scenario, SR and ASC against the team size (the paper's Figs. 8 and 9), with 95 % interval bars;
    one PNG each."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    prefix = Path(prefix)
    for scenario in dict.fromkeys(r.scenario for r in results):
        rows = [r for r in results if r.scenario == scenario]
        if len({r.agents for r in rows}) < 2:
            continue
        fig, (ax_sr, ax_asc) = plt.subplots(1, 2, figsize=(9, 3.6))
        for policy in dict.fromkeys(r.policy for r in rows):
            pr = sorted((r for r in rows if r.policy == policy), key=lambda r: r.agents)
            n = [r.agents for r in pr]
            for ax, key, marker in ((ax_sr, "SR", "o"), (ax_asc, "ASC", "s")):
                y = [r.metrics[key] for r in pr]
                ci = [r.metrics.get(f"{key}_ci") for r in pr]
                # the 95 % interval as an error bar where every point has one (metric_intervals)
                err = None if any(c is None for c in ci) else \
                    [[v - c[0] for v, c in zip(y, ci)], [c[1] - v for v, c in zip(y, ci)]]
                ax.errorbar(n, y, yerr=err, marker=marker, capsize=3, label=policy)
        # the paper's HMA-SAR points that its text gives (docs/rules.md §Paper figures): 2 and 5 agents, drawn where we evaluated them
        paper = {n: v for n, v in PAPER_AGENT_POINTS.get(scenario, {}).items() if n in {r.agents for r in rows}}
        if paper:
            n = sorted(paper)
            ax_sr.plot(n, [paper[k][0] for k in n], "kx", markersize=8, label="HMA-SAR (paper)")
            ax_asc.plot(n, [paper[k][1] for k in n], "kx", markersize=8, label="HMA-SAR (paper)")
        for ax, label in ((ax_sr, "SR (%)"), (ax_asc, "ASC (steps)")):
            ax.set_xlabel("agents")
            ax.set_ylabel(label)
            ax.set_xticks(sorted({r.agents for r in rows}))
            ax.grid(alpha=0.3)
        ax_sr.set_ylim(0, 103)
        ax_asc.legend(fontsize=8)
        fig.suptitle(f"Scenario {scenario}: SR and ASC against the number of agents")
        fig.tight_layout()
        out = prefix.with_name(f"{prefix.name}_{scenario}_agents.png")
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_name(out.name + ".tmp")
        fig.savefig(tmp, dpi=120, format="png")
        plt.close(fig)
        os.replace(tmp, out)
        written.append(out)
    return written

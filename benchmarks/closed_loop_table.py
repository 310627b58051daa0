"""The grid against the loop: closed-loop ROS episodes beside the grid episodes of the same maps.

For each (scenario, agents, policy) and each of the first --maps validation maps it runs one
closed-loop episode (`python -m hmasar_ti.ros closed_loop ... --map validation:INDEX`, a subprocess
with --timeout) against a roscore this script starts on a free port (and stops at the end, also on
an error or Ctrl-C), and the grid's own evaluation (`evaluate.py`, episode i on validation map i,
the same eval.seed) of the same maps. It writes one JSON (atomically, after every episode) with
every closed-loop episode, the grid's per-episode steps / found / success, and per (scenario,
agents, policy) both sides' SR and ASC over the maps the loop ran, the loop's targets found, wall
contacts and wall seconds per simulated second; and prints the markdown table.

SR: all targets found within --max-steps; ASC: the mean of the episodes' steps, --max-steps for a
failure (as the grid counts them, docs/rules.md §Metrics).

Resume-friendly: an episode already in --out (same scenario, agents, policy, map, max_steps) is not
run again; the grid's evaluation is reused while it covers the maps asked for. Episodes run map by
map (every cell's map 0, then every cell's map 1, ...), so a run stopped early leaves every cell
with about as many maps. Episodes that failed to run (time-out, a node's error) are recorded with
their error and retried on the next run; they are left out of the table.

run: python benchmarks/closed_loop_table.py [--maps 20] [--scenarios alpha,beta] [--agents 2,3]
     [--policies coordinated,belief,hct] [--max-steps 250] [--timeout 900]
     [--out benchmarks/results/closed_loop_validation.json] [--md PATH]
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_OUT = ROOT / "benchmarks" / "results" / "closed_loop_validation.json"
EPISODE_KEYS = ("found", "targets", "success", "steps", "mission_time_s", "wall_contacts", "robot_contacts",
                "distance_m", "sim_s", "wall_s", "wall_per_sim_s", "total_wall_s")


# ------------------------------------------------------------------------------------------ pure part
def episode_key(scenario: str, agents: int, policy: str, map_index: int, max_steps: int) -> str:
    return f"{scenario}/{int(agents)}/{policy}/{int(map_index)}/{int(max_steps)}"


def cell_key(scenario: str, agents: int, policy: str) -> str:
    return f"{scenario}/{int(agents)}/{policy}"


def _mean(values) -> float | None:
    values = list(values)
    return sum(values) / len(values) if values else None


def build_table(episodes: list[dict], grid: dict, cells, max_steps: int) -> list[dict]:
    """One row per (scenario, agents, policy) of `cells`, over the maps whose closed-loop episode ran.

    episodes: records with scenario, agents, policy (the name asked for), map_index, max_steps,
    success, steps, found, targets, wall_contacts (per robot), sim_s, wall_s (records with an
    `error` are skipped). grid: cell_key -> {"episode_steps", "episode_found", "episode_success"},
    index i = validation map i. Loop SR / ASC count a failure as max_steps steps; the grid's are over
    the same maps; `grid_*_all` over every map the grid evaluated."""
    rows = []
    for scenario, agents, policy in cells:
        eps = sorted((e for e in episodes if e.get("error") is None and e["scenario"] == scenario
                      and int(e["agents"]) == int(agents) and e["policy"] == policy
                      and int(e["max_steps"]) == int(max_steps)), key=lambda e: e["map_index"])
        g = grid.get(cell_key(scenario, agents, policy))
        maps = [int(e["map_index"]) for e in eps]
        row = {"scenario": scenario, "agents": int(agents), "policy": policy, "maps": len(maps),
               "map_indices": maps}
        if eps:
            steps = [int(e["steps"]) if e["success"] else int(max_steps) for e in eps]
            sim = sum(float(e["sim_s"]) for e in eps)
            row.update({
                "loop_SR": 100.0 * sum(bool(e["success"]) for e in eps) / len(eps),
                "loop_ASC": _mean(steps),
                "loop_found": _mean(int(e["found"]) for e in eps),
                "targets": int(eps[0]["targets"]),
                "loop_wall_contacts": _mean(sum(e["wall_contacts"]) for e in eps),
                "loop_mission_time_s": _mean(float(e["mission_time_s"]) for e in eps),
                "wall_per_sim_s": sum(float(e["wall_s"]) for e in eps) / sim if sim > 0 else None,
                "loop_wall_s": sum(float(e.get("total_wall_s", e["wall_s"])) for e in eps),
            })
        if g is not None:
            n = len(g["episode_steps"])
            on = [m for m in maps if m < n]
            if on:
                row.update({
                    "grid_SR": 100.0 * sum(bool(g["episode_success"][m]) for m in on) / len(on),
                    "grid_ASC": _mean(min(int(g["episode_steps"][m]), int(max_steps)) if g["episode_success"][m]
                                      else int(max_steps) for m in on),
                    "grid_found": _mean(int(g["episode_found"][m]) for m in on),
                    "both_success": sum(bool(g["episode_success"][m]) and bool(e["success"])
                                        for m, e in zip(maps, eps) if m < n),
                    "grid_only_success": sum(bool(g["episode_success"][m]) and not bool(e["success"])
                                             for m, e in zip(maps, eps) if m < n),
                    "loop_only_success": sum(not bool(g["episode_success"][m]) and bool(e["success"])
                                             for m, e in zip(maps, eps) if m < n),
                })
            row.update({"grid_maps_all": n,
                        "grid_SR_all": 100.0 * sum(map(bool, g["episode_success"])) / n if n else None,
                        "grid_ASC_all": _mean(int(s) if ok else int(max_steps)
                                              for s, ok in zip(g["episode_steps"], g["episode_success"]))})
        rows.append(row)
    return rows


def _f(value, fmt: str) -> str:
    return "-" if value is None else format(value, fmt)


def markdown(rows: list[dict]) -> str:
    head = ("| scenario | robots | policy | maps | grid SR | loop SR | grid ASC | loop ASC | grid found | loop found "
            "| success on both / grid only / loop only | wall contacts | mission s | wall s per sim s |")
    lines = [head, "|" + " --- |" * 14]
    for r in rows:
        split = (f"{r['both_success']} / {r['grid_only_success']} / {r['loop_only_success']}"
                 if "both_success" in r else "-")
        lines.append(f"| {r['scenario']} | {r['agents']} | `{r['policy']}` | {r['maps']} | {_f(r.get('grid_SR'), '.0f')} "
                     f"| {_f(r.get('loop_SR'), '.0f')} | {_f(r.get('grid_ASC'), '.1f')} | {_f(r.get('loop_ASC'), '.1f')} "
                     f"| {_f(r.get('grid_found'), '.2f')} | {_f(r.get('loop_found'), '.2f')} | {split} "
                     f"| {_f(r.get('loop_wall_contacts'), '.1f')} | {_f(r.get('loop_mission_time_s'), '.0f')} "
                     f"| {_f(r.get('wall_per_sim_s'), '.3f')} |")
    return "\n".join(lines)


# ------------------------------------------------------------------------------------------ running
def atomic_json(path: Path, data) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(data, f, indent=1)
            f.write("\n")
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def child_env(ros_dir: Path, port: int) -> dict:
    env = dict(os.environ, ROS_MASTER_URI=f"http://127.0.0.1:{port}", ROS_HOSTNAME="127.0.0.1",
               ROS_HOME=str(ros_dir), ROS_LOG_DIR=str(ros_dir / "log"), MPLBACKEND="Agg",
               OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    env.setdefault("TI_OFFLINE_CACHE_FILE_PATH", str(ROOT / ".ti_cache"))
    return env


class Roscore:
    """A roscore on a free port, in its own process group; stopped by stop() (SIGINT, then SIGKILL)."""

    def __init__(self, ros_dir: Path):
        if shutil.which("roscore") is None:
            raise SystemExit("error: no 'roscore' on PATH (apt-get install ros-core python3-rospy, docs/ros-team.md)")
        self.port = free_port()
        self.env = child_env(ros_dir, self.port)
        self.proc = subprocess.Popen(["roscore", "-p", str(self.port)], env=self.env, stdout=subprocess.DEVNULL,
                                     stderr=subprocess.DEVNULL, start_new_session=True)
        deadline = time.time() + 60
        while subprocess.run(["rostopic", "list"], env=self.env, capture_output=True).returncode != 0:
            if self.proc.poll() is not None or time.time() > deadline:
                self.stop()
                raise SystemExit(f"error: roscore on port {self.port} did not come up within 60 s")
            time.sleep(0.5)

    def stop(self) -> None:
        if self.proc.poll() is not None:
            return
        try:
            os.killpg(self.proc.pid, signal.SIGINT)
            self.proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait()
        except ProcessLookupError:
            pass


def grid_results(maps: int, scenarios, agents, policies, max_steps: int, work: Path, env: dict, overrides) -> dict:
    """cell_key -> the grid's per-episode lists from `evaluate.py --out` on the first `maps` validation maps."""
    out = work / "grid.json"
    cmd = [sys.executable, str(ROOT / "evaluate.py"), "--policy", ",".join(policies), f"eval.episodes={maps}",
           f"eval.num_envs={maps}", f"eval.agents=[{','.join(map(str, agents))}]",
           f"eval.scenarios=[{','.join(scenarios)}]", f"eval.max_steps={max_steps}", "device=cpu",
           "--out", str(out), "--no-progress", *overrides]
    print("grid:", " ".join(cmd[1:]), flush=True)
    r = subprocess.run(cmd, env=env, cwd=ROOT, capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(f"error: the grid evaluation failed ({r.returncode}):\n{r.stderr[-3000:]}")
    rows = json.loads(out.read_text())["results"]
    grid = {}
    for row in rows:
        base = next((p for p in policies if row["policy"] == p or row["policy"].startswith(p + "+")), row["policy"])
        grid[cell_key(row["scenario"], row["agents"], base)] = {
            "grid_policy": row["policy"], **{k: row[k] for k in ("episode_steps", "episode_found", "episode_success")}}
    return grid


def run_episode(env: dict, scenario: str, agents: int, policy: str, index: int, max_steps: int, timeout: float,
                work: Path, overrides) -> dict:
    out = work / f"{scenario}_{agents}_{policy}_{index}.json"
    out.unlink(missing_ok=True)
    cmd = [sys.executable, "-m", "hmasar_ti.ros", "closed_loop", "--policy", policy, "--scenario", scenario,
           "--agents", str(agents), "--map", f"validation:{index}", "--max-steps", str(max_steps), "--out", str(out),
           "--timeout", str(timeout), *overrides]
    rec = {"scenario": scenario, "agents": agents, "policy": policy, "map_index": index, "max_steps": max_steps,
           "map": f"validation:{index}"}
    t0 = time.perf_counter()
    log = work / "command.log"
    with open(log, "w") as f:
        # its own process group: a Ctrl-C reaches this script, which then stops the command with SIGINT
        # (closed_loop stops its two nodes on SIGINT), instead of killing it and orphaning the nodes
        proc = subprocess.Popen(cmd, env=env, cwd=ROOT, stdout=f, stderr=subprocess.STDOUT, start_new_session=True)
        try:
            rc = proc.wait(timeout=timeout + 120)
            err = ""
        except subprocess.TimeoutExpired:
            rc, err = -1, f"the closed_loop command did not end within {timeout + 120:.0f} s; "
        finally:
            if proc.poll() is None:
                try:
                    os.killpg(proc.pid, signal.SIGINT)
                    proc.wait(timeout=60)
                except subprocess.TimeoutExpired:
                    os.killpg(proc.pid, signal.SIGKILL)
                    proc.wait()
                except ProcessLookupError:
                    pass
    err += log.read_text(errors="replace")[-2000:]
    rec["command_wall_s"] = round(time.perf_counter() - t0, 2)
    if rc != 0 or not out.exists():
        rec["error"] = f"exit status {rc}: {err}"
        return rec
    res = json.loads(out.read_text())
    rec.update({k: res.get(k) for k in EPISODE_KEYS})
    rec["run_policy"] = res.get("policy")
    team = res.get("team") or {}
    rec["team"] = {k: v for k, v in team.items() if not isinstance(v, (list, dict))}
    rec["found_steps"] = [f.get("team_step") for f in res.get("found_targets", [])]
    return rec


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--maps", type=int, default=20, help="the first K validation maps (default 20)")
    p.add_argument("--scenarios", default="alpha,beta")
    p.add_argument("--agents", default="2,3")
    p.add_argument("--policies", default="coordinated,belief,hct")
    p.add_argument("--max-steps", type=int, default=250)
    p.add_argument("--grid-maps", type=int, default=20,
                   help="the grid is evaluated on at least this many maps (its SR / ASC over all of them beside)")
    p.add_argument("--timeout", type=float, default=900.0, help="--timeout of each closed_loop command (wall s)")
    p.add_argument("--out", default=str(DEFAULT_OUT), help="the results JSON (resumed if present)")
    p.add_argument("--md", default=None, help="also write the markdown table here (default: --out with .md)")
    p.add_argument("--table-only", action="store_true", help="run nothing: print the table of --out")
    p.add_argument("--deadline", default=None,
                   help="start no episode after this UTC time (HH:MM), e.g. to end a run on time; resume later")
    p.add_argument("overrides", nargs="*", metavar="key=value", help="config overrides for both sides")
    args = p.parse_args(argv)
    scenarios = [s.strip() for s in args.scenarios.split(",") if s.strip()]
    agents = [int(a) for a in args.agents.split(",") if a.strip()]
    policies = [s.strip() for s in args.policies.split(",") if s.strip()]
    cells = [(s, a, pol) for s in scenarios for a in agents for pol in policies]
    out = Path(args.out)
    md = Path(args.md) if args.md else out.with_suffix(".md")
    data = json.loads(out.read_text()) if out.exists() else {}
    data.setdefault("episodes", [])
    data.setdefault("grid", {})

    def save():
        data["table"] = build_table(data["episodes"], data["grid"], cells, args.max_steps)
        data["machine"] = {"platform": platform.platform(), "processor": cpu_model(),
                           "cpus": os.cpu_count(), "python": platform.python_version()}
        if not args.table_only:
            data["command"] = "python benchmarks/closed_loop_table.py " + " ".join(argv if argv is not None
                                                                                  else sys.argv[1:])
        atomic_json(out, data)
        text = markdown(data["table"])
        md.parent.mkdir(parents=True, exist_ok=True)
        tmp = md.with_name(f".{md.name}.tmp")
        tmp.write_text(text + "\n")
        os.replace(tmp, md)
        return text

    if args.table_only:
        print(save())
        return 0
    deadline = None
    if args.deadline:
        hh, mm = (int(x) for x in args.deadline.split(":"))
        now = time.gmtime()
        deadline = time.time() + ((hh * 60 + mm) - (now.tm_hour * 60 + now.tm_min)) * 60 - now.tm_sec
    t_start = time.perf_counter()
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))    # SIGTERM too stops the command and the roscore
    with tempfile.TemporaryDirectory(prefix="closed_loop_table_") as tmpdir:
        work = Path(tmpdir)
        core = None
        try:
            need = max(args.maps, args.grid_maps, 1)
            have = [g for k, g in data["grid"].items() if k in {cell_key(*c) for c in cells}]
            if (len(have) < len(cells) or min(len(g["episode_steps"]) for g in have) < need
                    or data.get("grid_max_steps") not in (None, args.max_steps)):
                data["grid"].update(grid_results(need, scenarios, agents, policies, args.max_steps, work,
                                                 child_env(work / "ros", 0), args.overrides))
                data["grid_max_steps"] = args.max_steps
                save()
            done = {episode_key(e["scenario"], e["agents"], e["policy"], e["map_index"], e["max_steps"])
                    for e in data["episodes"] if e.get("error") is None}
            todo = [(s, a, pol, i) for i in range(args.maps) for (s, a, pol) in cells
                    if episode_key(s, a, pol, i, args.max_steps) not in done]
            print(f"{len(todo)} closed-loop episodes to run ({len(done)} already in {out})", flush=True)
            if todo:
                core = Roscore(work / "ros")
                print(f"roscore on port {core.port}", flush=True)
            for n, (s, a, pol, i) in enumerate(todo, 1):
                if deadline is not None and time.time() > deadline:
                    print(f"--deadline {args.deadline} passed: {len(todo) - n + 1} episodes left for a later run",
                          flush=True)
                    break
                rec = run_episode(core.env, s, a, pol, i, args.max_steps, args.timeout, work, args.overrides)
                key = episode_key(s, a, pol, i, args.max_steps)
                data["episodes"] = [e for e in data["episodes"]
                                    if episode_key(e["scenario"], e["agents"], e["policy"], e["map_index"],
                                                   e["max_steps"]) != key] + [rec]
                save()
                if rec.get("error"):
                    print(f"[{n}/{len(todo)}] {key}: FAILED {rec['error'][:300]}", flush=True)
                else:
                    print(f"[{n}/{len(todo)}] {key}: found {rec['found']}/{rec['targets']}, steps {rec['steps']}, "
                          f"wall contacts {sum(rec['wall_contacts'])}, {rec['command_wall_s']:.0f} s "
                          f"({time.perf_counter() - t_start:.0f} s in all)", flush=True)
        finally:
            if core is not None:
                core.stop()
    print(save())
    return 0


if __name__ == "__main__":
    sys.exit(main())

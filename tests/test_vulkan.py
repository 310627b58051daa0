"""The simulator on Taichi's Vulkan backend equals the CPU backend bit for bit.

Taichi runs one arch per process, so both rollouts run as scripts (tests/backend_rollout.py), each
in a subprocess of its own, every case in one process per backend, both with `fast_math: false`
(with fast math the CPU backend reassociates float sums and the view reward's last bit moves).
Vulkan copies the CPU tensors to the device and back at every launch and runs the GPU loop
structure (one thread per rule and agent, the observation one thread per element), so these tests
see what no CPU run shows: arguments that alias one storage, arrays a kernel writes without
reading, constructs a GPU compiler treats differently, order dependences and races. Where no
Vulkan device exists (Debian's `mesa-vulkan-drivers` brings a software one) they are skipped."""
import subprocess
import sys

import numpy as np
import pytest
from backend_rollout import ROOT

STEPS = 30
# (scenario, agents, layout, rules): the GPU loop structure (Vulkan's default) for both scenarios
# and 2-5 agents, and the CPU loop structure on Vulkan, so that no construct hides behind the
# default, on small maps; and the configs' own rules on 60 x 60 maps, where a thread that scans the
# whole map many times would exceed what a GPU thread may loop (docs/gpu.md)
CASES = [("alpha", 2, "default", "small"), ("beta", 2, "default", "small"), ("alpha", 3, "default", "small"),
         ("beta", 3, "default", "small"), ("alpha", 4, "default", "small"), ("beta", 4, "default", "small"),
         ("alpha", 5, "default", "small"), ("beta", 5, "default", "small"), ("beta", 3, "off", "small"),
         ("alpha", 2, "default", "paper"), ("alpha", 5, "default", "paper"), ("beta", 5, "default", "paper")]


def run_rollouts(device: str, path) -> dict:
    args = [sys.executable, str(ROOT / "tests" / "backend_rollout.py"), "--device", device, "--out", str(path),
            "--steps", str(STEPS), "--fast-math", "off"]
    for scenario, agents, layout, rules in CASES:
        args += ["--case", f"{scenario}:{agents}:{layout}:{rules}"]
    run = subprocess.run(args, capture_output=True, text=True, timeout=1800)
    assert run.returncode == 0, run.stderr[-3000:]
    if device == "vulkan":
        assert "Taichi kernels run on vulkan" in run.stderr   # the start-up line
    return dict(np.load(path))


@pytest.fixture(scope="module")
def rollouts(tmp_path_factory):
    from conftest import taichi_backend
    reason = taichi_backend("vulkan")
    if reason:
        pytest.skip(reason)
    folder = tmp_path_factory.mktemp("backends")
    return run_rollouts("cpu", folder / "cpu.npz"), run_rollouts("vulkan", folder / "vulkan.npz")


def case_arrays(arrays: dict, index: int) -> dict:
    prefix = f"{index}__"
    return {k[len(prefix):]: v for k, v in arrays.items() if k.startswith(prefix)}


@pytest.mark.parametrize("index", range(len(CASES)), ids=[f"{s}-{a}-{lay}-{r}" for s, a, lay, r in CASES])
def test_vulkan_rollout_equals_the_cpu_backend(rollouts, index):
    """Observations, rewards, episode ends, final observations and the state, every step."""
    cpu, gpu = (case_arrays(r, index) for r in rollouts)
    assert str(cpu["taichi_arch"]) == "cpu" and str(gpu["taichi_arch"]) == "vulkan"
    assert bool(gpu["gpu_layout"]) == (CASES[index][2] == "default") and not bool(cpu["gpu_layout"])
    assert cpu["done"].sum() > 0 and cpu["repeating"].sum() > 0   # restarts and repeat terms happened
    if CASES[index][0] == "alpha":
        assert (cpu["start_targets"] >= 0).all()   # alpha places every target at the start
    for key, value in cpu.items():
        if key in ("taichi_arch", "gpu_layout"):
            continue
        other = gpu[key]
        assert value.shape == other.shape, key
        same = (np.array_equal(value.view(np.uint32), other.view(np.uint32)) if value.dtype == np.float32
                else np.array_equal(value, other))
        if not same:
            where = np.argwhere(value != other)
            pytest.fail(f"{key} differs first at (step, env, ...) {where[0].tolist() if len(where) else '?'}; "
                        f"{len(where)} elements")


def test_unknown_device_is_refused_by_name():
    from hmasar_ti.config import ConfigError, load_config
    with pytest.raises(ConfigError, match="'device'.*opengl.*one of auto, cpu, cuda, vulkan"):
        load_config(None, ["device=opengl"])
    if sys.platform != "darwin":
        with pytest.raises(ConfigError, match="metal exists on macOS only"):
            load_config(None, ["device=metal"])


def test_vulkan_keeps_tensors_on_the_cpu_and_auto_never_picks_it():
    from hmasar_ti.runtime import resolve_device, taichi_arch_name
    assert resolve_device("vulkan").type == "cpu" and taichi_arch_name("vulkan") == "vulkan"
    assert taichi_arch_name("auto") in ("cpu", "cuda")


def test_fast_math_cannot_change_in_a_running_process():
    from hmasar_ti.runtime import DeviceError, init_taichi
    init_taichi("cpu")
    with pytest.raises(DeviceError, match="fast_math=True in this process; cannot switch to fast_math=False"):
        init_taichi("cpu", fast_math=False)


# the planners that assign goals in rounds, with 5 agents on 60 x 60 maps: each environment's rounds
# in one thread would loop past what the software device allows one invocation (docs/gpu.md)
PLANNER_EVAL = ["--policy", "coordinated,belief", "--no-hybrid", "--no-progress", "fast_math=false",
                "eval.maps=generated:4:5", "eval.episodes=4", "eval.num_envs=4", "eval.agents=[5]"]


def evaluate_on(device: str, out) -> list:
    import json
    run = subprocess.run([sys.executable, str(ROOT / "evaluate.py"), *PLANNER_EVAL, f"device={device}",
                          "--out", str(out)], cwd=ROOT, capture_output=True, text=True, timeout=1800)
    assert run.returncode == 0, run.stderr[-3000:]
    assert f"Taichi kernels run on {device}" in run.stderr or device == "cpu"
    return json.loads(out.read_text())["results"]


def test_planner_episodes_on_vulkan_equal_the_cpu_backend(tmp_path):
    """coordinated and belief with 5 agents: every episode's steps and targets found equal on both backends."""
    from conftest import taichi_backend
    reason = taichi_backend("vulkan")
    if reason:
        pytest.skip(reason)
    cpu, gpu = evaluate_on("cpu", tmp_path / "cpu.json"), evaluate_on("vulkan", tmp_path / "vulkan.json")
    assert [(r["policy"], r["scenario"], r["agents"]) for r in cpu] == \
        [(r["policy"], r["scenario"], r["agents"]) for r in gpu] and len(cpu) == 4
    for a, b in zip(cpu, gpu):
        assert a["SR"] > 0, a["policy"]   # the planners find targets here
        assert (a["episode_steps"], a["episode_found"]) == (b["episode_steps"], b["episode_found"]), \
            (a["policy"], a["scenario"])


# the rule tests, the reference trajectories, the fused step against the per-rule reference, the
# batch-size independence of evaluation and the goal-level policy's rounds, run again with every
# make_cfg config on Vulkan
RULE_TESTS = ["tests/test_env_rules.py", "tests/test_env_reference.py",
              "tests/test_step.py::test_step_equals_the_separate_kernels",
              "tests/test_step.py::test_held_episodes_stay_as_they_ended",
              "tests/test_evaluation.py::test_results_do_not_depend_on_the_batch_size",
              "tests/test_goal_policy.py::test_the_untrained_policy_is_the_belief_planner[beta-3]",
              "tests/test_goal_policy.py::test_candidates_and_features_agree_with_a_plain_python_bfs",
              "tests/test_goal_policy.py::test_the_candidates_are_the_greedy_picks_of_the_planners_utility"]


def test_rule_tests_pass_on_vulkan():
    from conftest import taichi_backend
    reason = taichi_backend("vulkan")
    if reason:
        pytest.skip(reason)
    import os
    env = {**os.environ, "HMASAR_TEST_DEVICE": "vulkan"}
    run = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *RULE_TESTS],
                         cwd=ROOT, env=env, capture_output=True, text=True, timeout=1800)
    assert run.returncode == 0, run.stdout[-4000:] + run.stderr[-2000:]
    assert "HMASAR_TEST_ARCH vulkan" in run.stdout   # they ran on Vulkan, not the CPU
    assert " passed" in run.stdout and " failed" not in run.stdout


GOAL_PROBE = """
import sys, torch
sys.path.insert(0, sys.argv[2])
from conftest import make_cfg
from hmasar_ti import load_maps
from hmasar_ti.env import SearchEnv
from hmasar_ti.network import GoalActor
from hmasar_ti.policies.goal import GoalPolicy
cfg = make_cfg("env.scenario=beta", "env.num_agents=3", "fast_math=false")
torch.manual_seed(0)
actors = [GoalActor.from_config(cfg).eval() for _ in range(3)]
for actor in actors:   # a correction that moves the arg-max off the planner's goal
    torch.nn.init.normal_(actor.head.weight, std=1.0)
policy = GoalPolicy(cfg, actors, 3)
env = SearchEnv(cfg, load_maps("generated:4:7"), 4, seed=2)
env.reset()
policy.reset(env)
out = {"actions": [], "goal": [], "reward": []}
for _ in range(40):
    a = policy.act(env).clone()
    out["actions"].append(a)
    out["goal"].append(policy.goal.clone())
    out["reward"].append(env.step(a.long())[1].clone())
torch.save({k: torch.stack(v) for k, v in out.items()}, sys.argv[1])
"""


def test_goal_policy_on_vulkan_equals_the_cpu_backend(tmp_path):
    """hct_goal with a correction that is not zero (the arg-max leaves the planner's goal): the same
    goals, actions and rewards on both backends, step for step."""
    from conftest import taichi_backend
    reason = taichi_backend("vulkan")
    if reason:
        pytest.skip(reason)
    import os
    import torch
    probe = tmp_path / "goal_probe.py"   # Taichi compiles kernels from their source file
    probe.write_text(GOAL_PROBE)
    results = {}
    for device in ("cpu", "vulkan"):
        env = {**os.environ, "HMASAR_TEST_DEVICE": device}
        run = subprocess.run([sys.executable, str(probe), str(tmp_path / f"{device}.pt"), str(ROOT / "tests")],
                             cwd=ROOT, env=env, capture_output=True, text=True, timeout=900)
        assert run.returncode == 0, run.stderr[-3000:]
        assert ("Taichi kernels run on vulkan" in run.stderr) == (device == "vulkan")
        results[device] = torch.load(tmp_path / f"{device}.pt")
    cpu, gpu = results["cpu"], results["vulkan"]
    assert (cpu["goal"] >= 0).any()
    for key in cpu:
        assert torch.equal(cpu[key], gpu[key]), key


LOOP_PROBE = """
import taichi as ti, torch
ti.init(arch=ti.vulkan, offline_cache=False, log_level=ti.TRACE)   # TRACE names the device on stderr
@ti.kernel
def count(out: ti.types.ndarray(dtype=ti.i32, ndim=1), n: ti.i32, m: ti.i32):
    for e in range(out.shape[0]):
        s = 0
        for i in range(n):
            for j in range(m):
                s += 1
        out[e] = s
out = torch.zeros(4, dtype=torch.int32)
count(out, 1, 100000)
flat = int(out[0])
count(out, 400, 250)
print("LOOPS", flat, int(out[0]))
"""


def test_the_software_device_stops_long_loops(tmp_path):
    """What docs/gpu.md says of lavapipe: an invocation stops after 65,535 loop iterations, all its
    loops together (a real GPU runs all 100,000)."""
    from conftest import taichi_backend
    reason = taichi_backend("vulkan")
    if reason:
        pytest.skip(reason)
    probe = tmp_path / "loop_probe.py"   # Taichi compiles kernels from their source file
    probe.write_text(LOOP_PROBE)
    run = subprocess.run([sys.executable, str(probe)], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    flat, nested = (int(v) for v in run.stdout.split("LOOPS")[1].split())
    if 'Vulkan Device "llvmpipe' in run.stderr:   # Mesa's lavapipe
        # the nested loops stop near the same count: the outer loop's iterations count as well
        assert flat == 65535 and 60_000 <= nested <= 65535, (flat, nested)
    else:
        assert flat == 100000 and nested == 100000, (flat, nested)

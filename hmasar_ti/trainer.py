"""The one runner loop: collect a rollout from the batched env, update, curriculum, log, checkpoint.

    cfg -> maps -> SearchEnv (E environments on the device) -> algorithm (ALGORITHMS[cfg.algo.name])
    every iteration:
        T = algo.rollout_steps steps: act on env.obs, env.step, copy obs/actions/rewards/dones
            into the device Rollout buffer (the env's tensors are its own, overwritten each step)
        algo.update(rollout)
        curriculum.observe(finished episodes' returns) -> env.set_step_limits(t range)   (eqs. 3-4)
        metrics.csv row, tqdm, checkpoint (atomic) every train.checkpoint_every iterations

Per step nothing crosses between host and device: episode statistics accumulate in device
tensors and are read once per iteration. A run folder `runs/<train.name>/` holds config.yaml (the
merged config), metrics.csv, curves.png (hmasar_ti/run_folder.py), last.pt (full state, for --resume)
and best.pt (hmasar_ti/checkpoint.py).

Under torchrun (`world`, hmasar_ti/distributed.py) every rank runs this loop on its own environments;
gradients are averaged at every optimiser step, the curriculum decides on rank 0, and only rank 0
writes the run folder. `train.tensorboard` also writes every metrics row to runs/<name>/tb/.

Reproducibility: network initialisation comes from torch.manual_seed(train.seed), every random
draw of the trainer and algorithm from one torch.Generator seeded with train.seed, and the env's
from its counter-based streams (docs/rules.md §World). A checkpoint holds the env's state tensors, the
generator's state, the optimisers and the curriculum, so resuming continues the same sequence.
"""
from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import torch

from .algorithms import get_algorithm  # importing it registers hct, happo, happo_nc, mappo, masac
from .algorithms.rollout import Rollout
from .checkpoint import (CheckpointError, check_resumable, export_model, load_checkpoint, save_checkpoint,
                         warm_start_state)
from .config import REPO_ROOT, Config, load_config, resolve_path
from .curriculum import Curriculum
from .env import SearchEnv
from .maps import resolve_training_maps
from .network import PRIVILEGED_PLANES
from .precision import describe_precision, device_name, tune_host_allocator
from .run_folder import RunFolder

METRIC_FIELDS = ["iteration", "env_steps", "wall_s", "steps_per_s", "E", "t_lo", "t_hi", "episodes",
                 "mean_reward", "best_reward", "stale", "success_rate", "mean_found", "mean_length",
                 "collisions", "rollout_s", "update_s", "policy_loss", "value_loss", "entropy", "approx_kl",
                 "clip_fraction", "q_loss", "alpha", "window_R", "counted"]


def env_state(env: SearchEnv) -> dict:
    """Every state tensor of the env (copies), plus its step-limit range and episode counter."""
    tensors = {k: v.detach().clone() for k, v in env.state_tensors().items()}
    return {"tensors": tensors, "limit_lo": env.limit_lo, "limit_hi": env.limit_hi, "started": env._started}


def load_env_state(env: SearchEnv, state: dict) -> None:
    for k, v in state["tensors"].items():
        cur = getattr(env, k)
        if cur.shape != v.shape:
            raise ValueError(f"saved env tensor {k} has shape {tuple(v.shape)}, this env {tuple(cur.shape)}")
        cur.copy_(v)
    env.set_step_limits(state["limit_lo"], state["limit_hi"])
    env._started = bool(state["started"])
    if env._started:
        env.rebuild_observation()


class Trainer:
    """One training run (under torchrun: this rank's share of it): the env, the algorithm, the
    curriculum and the rollout buffer, stepped by `run` until train.total_steps, the curriculum's end
    or train.max_wall_s; the main process also writes the run folder."""

    def __init__(self, cfg: Config, run_dir: str | os.PathLike | None = None, maps=None, resume: bool = False,
                 world=None):
        self.cfg = cfg
        tr = cfg.train
        self.world = world                      # hmasar_ti.distributed.World under torchrun, None in one process
        self.main = world is None or world.is_main   # only the main process writes the run folder
        if tr.torch_threads:
            torch.set_num_threads(tr.torch_threads)
        if tr.tune_allocator:
            tune_host_allocator()
        self.run_dir = Path(run_dir) if run_dir is not None else REPO_ROOT / "runs" / tr.name
        torch.manual_seed(tr.seed)
        self.maps = maps if maps is not None else resolve_training_maps(cfg)
        self.env = SearchEnv(cfg, self.maps, tr.num_envs, seed=tr.seed, device=cfg.device)
        self.device = dev = self.env.device
        self.gen = torch.Generator(device=dev)
        self.gen.manual_seed(tr.seed if world is None else world.generator_seed(tr.seed))
        self.algo = get_algorithm(cfg.algo.name)(cfg, dev, self.gen)
        if world is not None:
            world.bind(self.algo)                # gradients averaged over the ranks; rank 0's initial networks
        if hasattr(self.algo, "bind_env"):       # algorithms that read the env itself (imitate's teacher)
            self.algo.bind_env(self.env)
        self.fields = METRIC_FIELDS + [k for k in getattr(self.algo, "extra_fields", list)() if k not in METRIC_FIELDS]
        if world is not None:
            self.fields.append("world_size")
        self.folder = RunFolder(self.run_dir, self.fields) if self.main else None
        if self.main:                            # train.log's only record of what `auto` became
            print(f"{tr.name}: {describe_precision(self.algo.precision, dev)}", file=sys.stderr)
        self.curriculum = Curriculum.from_config(cfg)
        E, N, S, T = tr.num_envs, cfg.env.num_agents, cfg.env.map_size, cfg.algo.rollout_steps
        self.privileged = bool(cfg.algo.critic_privileged)    # the critic sees env.privileged_state
        self.buf = Rollout.allocate(T, E, N, S, dev, PRIVILEGED_PLANES if self.privileged else 0)
        # device accumulators of episode statistics
        self.ep_return = torch.zeros(E, device=dev)          # (E,) running return (mean over agents) of each episode
        self.stats = torch.zeros(6, dtype=torch.float64, device=dev)  # episodes, return, success, found, length, collisions
        self.finished_returns = torch.zeros((T, E), dtype=torch.float64, device=dev)  # return of the episode ending at (t, e), 0 elsewhere
        # (E,) the env's running episode started under the current curriculum stage: only such episodes
        # enter the stage's window (set_step_limits reaches an episode only when it starts)
        self.in_stage = torch.ones(E, dtype=torch.bool, device=dev)
        self.stage_ended = torch.zeros((T, E), dtype=torch.bool, device=dev)  # (t, e) ended a stage episode
        self.iteration = 0
        self.env_steps = 0
        self.wall_s = 0.0
        self.best_score: tuple | None = None
        self._best_pending = False
        self.rows: list[dict] = []               # every iteration's metrics row (on resume: metrics.csv's)
        # one entry per start or resume of this run: a run that moves machines may change its precision
        # (`auto`) and speed, and the checkpoint says where
        self.launches: list[dict] = []
        if resume:
            self._resume()
        else:
            if cfg.algo.warm_start.init_from:
                self._warm_start(cfg.algo.warm_start.init_from)
                if world is not None:
                    world.bind(self.algo)
            self.env.set_step_limits(*self.curriculum.step_limit_range())
            self.env.reset(0 if world is None else world.first_episode())   # torchrun: disjoint episodes per rank
            if self.folder is not None:
                self.folder.start(cfg)
        self.launches.append({"from_iteration": self.iteration, "precision": self.algo.precision,
                              "hardware": device_name(dev), "torch_threads": torch.get_num_threads(),
                              "world_size": 1 if world is None else world.size})
        if tr.tensorboard and self.folder is not None:
            self.folder.open_tensorboard(purge_step=self.env_steps + 1 if resume else None)

    # ------------------------------------------------------------------ the loop
    def collect(self) -> None:
        """T env steps into self.buf, straight from the env's tensors."""
        env, buf, algo = self.env, self.buf, self.algo
        observe = getattr(algo, "observe", None)
        # algo.finish_bonus (not in the paper): a success at step t also pays finish_bonus x (max_steps - t) to
        # every agent, no less than the exploration reward the ended episode forgoes, so that finding the last
        # target early is not a loss of return (README, "The finish bonus")
        finish_bonus, max_steps = float(self.cfg.algo.finish_bonus), int(self.cfg.env.max_steps)
        for t in range(buf.rewards.shape[0]):
            obs = env.obs                                                   # (E, N, S, S) env's buffer
            buf.obs[t].copy_(obs)
            torch.div(env.step_count, env.step_limit, out=buf.time_frac[t])  # (E,) share of the step limit used
            privileged = env.privileged_state(out=buf.privileged[t]) if self.privileged else None  # (E, P, S, S)
            actions, logp, values = algo.act(obs, buf.time_frac[t], t, privileged)  # (E, N) x3
            buf.actions[t].copy_(actions)
            buf.logp[t].copy_(logp)
            buf.values[t].copy_(values)
            _, reward, done, info = env.step(actions)
            if observe is not None:
                observe(t, reward, done, info)                              # e.g. imitate's probe statistics
            buf.rewards[t].copy_(reward)                                    # (E, N)
            if finish_bonus:   # the learning signal only: the metrics and the curriculum keep the reward
                won = info.episode_success & done                           # (E,)
                buf.rewards[t].add_((finish_bonus * (max_steps - info.episode_steps) * won).unsqueeze(1))
            buf.dones[t].copy_(done)                                        # (E,)
            buf.truncated[t].copy_(info.truncated)                          # (E,)
            buf.final_obs[t].copy_(info.final_obs)                          # (E, N, S, S)
            # episode statistics, on the device
            self.ep_return += reward.mean(1)
            d = done.double()
            self.stats += torch.stack([d.sum(), (self.ep_return.double() * d).sum(),
                                       (info.episode_success & done).double().sum(),
                                       (info.episode_found.double() * d).sum(),
                                       (info.episode_steps.double() * d).sum(),
                                       info.collided.double().sum()])
            torch.mul(self.ep_return.double(), d, out=self.finished_returns[t])  # (E,) the ended episodes' returns
            torch.logical_and(done, self.in_stage, out=self.stage_ended[t])
            self.in_stage |= done                                           # the next episode starts in this stage
            self.ep_return.masked_fill_(done, 0.0)
        buf.next_obs.copy_(env.obs)
        torch.div(env.step_count, env.step_limit, out=buf.next_time_frac)
        if self.privileged:
            env.privileged_state(out=buf.next_privileged)

    def iterate(self) -> dict:
        """One iteration: rollout, update, curriculum. Returns the metrics row."""
        cfg = self.cfg
        t0 = time.perf_counter()
        self.stats.zero_()
        self.collect()
        t1 = time.perf_counter()
        upd = self.algo.update(self.buf)
        t2 = time.perf_counter()
        E, T = cfg.train.num_envs, cfg.algo.rollout_steps
        W = 1 if self.world is None else self.world.size   # torchrun: every rank's steps count
        self.iteration += 1
        self.env_steps += E * T * W
        self.wall_s += t2 - t0
        if self.world is not None:
            self.world.sum_(self.stats)                      # the episode statistics of every rank
        # one read per iteration: the statistics and the returns of the stage's episodes that ended, in the
        # order they finished (row-major over (t, e))
        host = torch.cat([self.stats, self.finished_returns[self.stage_ended]]).tolist()
        n, ret, succ, found, length, coll = host[:6]
        returns = host[6:]
        mean_reward = ret / n if n else float("nan")
        # E: the curriculum's, or the fixed step limit without curriculum
        row_e = self.curriculum.e if self.curriculum.enabled else self.cfg.env.max_steps
        lo, hi = self.env.limit_lo, self.env.limit_hi
        counted_before = self.curriculum.iterations
        if self.world is None:
            stepped = self.curriculum.observe(returns)
        else:   # rank 0 decides on every rank's returns; its curriculum and wall time reach every rank
            stepped, self.wall_s = self.world.decide_curriculum(self.curriculum, returns, self.wall_s)
        if stepped:
            self.env.set_step_limits(*self.curriculum.step_limit_range())
            self.in_stage.zero_()
        window_R = self.curriculum.window_mean
        row = {"iteration": self.iteration, "env_steps": self.env_steps, "wall_s": round(self.wall_s, 3),
               "steps_per_s": round(E * T * W / (t2 - t0), 1), "E": row_e, "t_lo": lo, "t_hi": hi, "episodes": int(n),
               "mean_reward": mean_reward, "best_reward": self.curriculum.best, "stale": self.curriculum.stale,
               "success_rate": succ / n if n else float("nan"), "mean_found": found / n if n else float("nan"),
               "mean_length": length / n if n else float("nan"), "collisions": coll / (E * T),
               "rollout_s": round(t1 - t0, 4), "update_s": round(t2 - t1, 4),
               "window_R": window_R if window_R is not None else float("nan"),
               "counted": int(self.curriculum.iterations > counted_before)}
        row.update({k: v for k, v in upd.items() if k in self.fields})
        if self.world is not None:
            row["world_size"] = W
        # best.pt: the furthest curriculum stage, then the best R in it, once the window is full (a mean of
        # the first few episodes of a stage would be a lucky draw that a full window rarely beats)
        if n and self.curriculum.window_full:
            score = (row_e, mean_reward if window_R is None else window_R)
            if self.best_score is None or score > self.best_score:
                self.best_score = score
                self._best_pending = True
        return row

    def done(self) -> bool:
        tr = self.cfg.train
        return (self.env_steps >= tr.total_steps or self.curriculum.finished
                or (tr.max_wall_s > 0 and self.wall_s >= tr.max_wall_s))

    def run(self) -> list[dict]:
        tr = self.cfg.train
        bar = None
        if tr.progress and self.main:
            from tqdm import tqdm
            bar = tqdm(total=tr.total_steps, initial=min(self.env_steps, tr.total_steps), unit="step",
                       dynamic_ncols=True, desc=tr.name)
        try:
            while not self.done():
                self._best_pending = False
                row = self.iterate()
                self.rows.append(row)
                if self.iteration % tr.log_every == 0 and self.folder is not None:
                    self.folder.append(row)
                if self.world is not None:
                    self._best_pending = self.world.broadcast(self._best_pending)  # every rank saves together
                if self._best_pending:
                    self.save(self.run_dir / "best.pt")
                if self.iteration % tr.checkpoint_every == 0:
                    self.save(self.run_dir / "last.pt")
                    self.plot()
                elif self.iteration % tr.plot_every == 0:
                    self.plot()
                if bar is not None:
                    bar.update(min(self.env_steps, tr.total_steps) - bar.n)
                    bar.set_postfix(sps=f"{row['steps_per_s']:.0f}", R=f"{row['mean_reward']:.2f}",
                                    SR=f"{row['success_rate']:.2f}", E=row["E"], refresh=False)
            self.save(self.run_dir / "last.pt")
            self.plot()
        finally:
            if bar is not None:
                bar.close()
            if self.folder is not None:
                self.folder.flush()
        return self.rows

    # ------------------------------------------------------------------ checkpoints
    def checkpoint_payload(self) -> dict:
        return {"kind": "train", "algo": self.cfg.algo.name, "config": self.cfg.to_dict(),
                "policy": self.algo.policy_state(),
                "meta": {"iteration": self.iteration, "env_steps": self.env_steps, "wall_s": self.wall_s,
                         "curriculum_E": self.curriculum.e, "curriculum_finished": self.curriculum.finished,
                         "best_score": self.best_score, "launches": self.launches},
                "algo_state": self.algo.state_dict(), "curriculum": self.curriculum.state_dict(),
                "trainer": {"iteration": self.iteration, "env_steps": self.env_steps, "wall_s": self.wall_s,
                            "best_score": self.best_score, "generator": self.gen.get_state(),
                            "ep_return": self.ep_return.clone(), "in_stage": self.in_stage.clone(),
                            "env": env_state(self.env)}}

    def save(self, path: Path) -> None:
        if self.world is None:
            save_checkpoint(path, self.checkpoint_payload())
        else:
            ranks = self.world.gather(self._rank_state())   # collective: every rank calls save together
            if self.main:
                payload = self.checkpoint_payload()
                payload["trainer"].update(world_size=self.world.size, ranks=ranks)
                save_checkpoint(path, payload)
        if self.folder is not None:
            self.folder.flush()

    def _rank_state(self) -> dict:
        """What differs between torchrun ranks: the env, the sampling generator, the running returns and
        the algorithm's per-rank state (hmasar_ti.distributed.RANK_LOCAL_ALGO_KEYS)."""
        from .distributed import RANK_LOCAL_ALGO_KEYS
        algo = {k: v for k, v in self.algo.state_dict().items() if k in RANK_LOCAL_ALGO_KEYS}
        return {"generator": self.gen.get_state(), "ep_return": self.ep_return.clone(),
                "in_stage": self.in_stage.clone(), "env": env_state(self.env),
                "algo": algo}

    def export(self, path: Path, source: str = "best.pt") -> None:
        export_model(load_checkpoint(self.run_dir / source), path)

    def _warm_start(self, source: str) -> None:
        """algo.warm_start.init_from: actors and critic from another run's checkpoint (imitate's, usually); fresh
        optimisers. Refused with the reason when it was trained for another agent count, map size or
        network, or when this algorithm cannot take a warm start."""
        if not hasattr(self.algo, "warm_start"):
            raise ValueError(f"algo.warm_start.init_from is set, but algo.name={self.cfg.algo.name} takes no warm start "
                             f"(hct, happo, happo_nc, mappo and masac do)")
        try:
            ckpt = load_checkpoint(resolve_path(source), map_location=self.device)
        except CheckpointError as exc:
            raise CheckpointError(f"algo.warm_start.init_from: {exc}") from None
        self.algo.warm_start(warm_start_state(ckpt, self.cfg.to_dict()), ckpt["path"])
        print(f"{self.cfg.train.name}: warm start from {ckpt['path']} ({ckpt['algo']}, "
              f"{ckpt.get('meta', {}).get('env_steps', '?')} env steps)", file=sys.stderr)

    def _resume(self) -> None:
        """The state of the run folder's last.pt: algorithm, curriculum, counters, generator, env (this rank's
        under torchrun); metrics.csv is cut back to the checkpoint's iteration."""
        ckpt = load_checkpoint(self.run_dir / "last.pt", map_location=self.device)
        check_resumable(ckpt, self.cfg.to_dict(), self.run_dir, 1 if self.world is None else self.world.size)
        st = ckpt["trainer"]
        mine = st["ranks"][self.world.rank] if self.world is not None else st
        self.algo.load_state_dict({**ckpt["algo_state"], **mine.get("algo", {})})
        self.curriculum.load_state_dict(ckpt["curriculum"])
        self.iteration, self.env_steps, self.wall_s = int(st["iteration"]), int(st["env_steps"]), float(st["wall_s"])
        self.best_score = tuple(st["best_score"]) if st["best_score"] is not None else None
        self.launches = list(ckpt.get("meta", {}).get("launches", []))   # absent before the record existed
        self.gen.set_state(mine["generator"].cpu())   # set_state takes a CPU ByteTensor, whatever the device
        self.ep_return.copy_(mine["ep_return"])
        if "in_stage" in mine:                       # absent in resume states that do not hold the key
            self.in_stage.copy_(mine["in_stage"])
        load_env_state(self.env, mine["env"])
        if self.folder is not None:                  # the run folder is rank 0's
            self.rows = self.folder.resume(self.cfg, self.iteration)

    def plot(self) -> None:
        """curves.png of the rows so far (the main process's)."""
        if self.folder is not None:
            self.folder.plot(self.rows, f"{self.cfg.train.name} ({self.cfg.algo.name}, {self.cfg.env.scenario})")


def train(config: str | os.PathLike | None, overrides=(), run_dir=None, world=None) -> Trainer:
    """Train from a config file plus overrides; returns the finished Trainer. `world`: this process's
    hmasar_ti.distributed.World under torchrun (None: the single-process path)."""
    cfg = load_config(config, list(overrides))
    trainer = Trainer(cfg, run_dir, world=world)
    trainer.run()
    return trainer


def resume(run_dir: str | os.PathLike, overrides=(), world=None) -> Trainer:
    """Continue the run in `run_dir` from its last.pt, with its saved config (plus overrides)."""
    run_dir = Path(run_dir)
    cfg = load_config(run_dir / "config.yaml", list(overrides))
    trainer = Trainer(cfg, run_dir, resume=True, world=world)
    trainer.run()
    return trainer

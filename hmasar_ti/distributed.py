"""Multi-process training: `torchrun --standalone --nproc_per_node K train.py --config FILE [key=value ...]`.

train.py sees torchrun's RANK / WORLD_SIZE variables and builds a `World` (gloo on the CPU, NCCL on
CUDA, one GPU per local rank); a plain `python train.py` builds none and runs the single-process path
unchanged. With K ranks:

- every rank steps its own `train.num_envs` environments (the value is per rank), with the same env
  seed and disjoint episode indices: rank r starts at episode r * floor((2**31 - 1) / K) and its
  auto-resets count on from there (a rank may run about 2.1e9 / K episodes before it would reach the
  next rank's range); its sampling generator is seeded with train.seed + 1_000_003 * r;
- the networks start identical (the same torch.manual_seed(train.seed) on every rank, then rank 0's
  parameters are broadcast) and stay identical: every optimiser step that goes through
  HAPPO._apply (hct, happo, happo_nc, mappo, imitate: each agent's step of the sequential update, the
  critic's, imitate's) averages the gradients over the ranks (one all-reduce of the flattened
  gradients) before the norm clip and the Adam step; the sequential update's agent order is rank 0's;
  the factor of eq. 10 is computed on each rank's own samples, and advantages are normalised over
  each rank's own rollout; the value normaliser is updated with every rank's returns;
- the episode statistics are summed over the ranks, the curriculum (eqs. 3-4) decides on rank 0 from
  the returns of every rank's finished episodes and its state is broadcast, and so is rank 0's wall time
  (train.max_wall_s) and its best.pt decision, so every rank stops and saves at the same iteration;
- only rank 0 writes the run folder: metrics.csv counts every rank's environment steps (env_steps,
  steps_per_s) and has a world_size column; last.pt and best.pt hold, besides rank 0's networks,
  each rank's env state, generator and per-rank algorithm state (`trainer.ranks`), so
  `torchrun ... train.py --resume RUN_DIR` with the same K restores every rank (another K is refused).

masac has its own optimiser steps and is refused here.
"""
from __future__ import annotations

import datetime
import os

import torch
import torch.distributed as dist

from .runtime import DeviceError, resolve_device

EPISODE_SPACE = 2**31 - 1            # SearchEnv's episode indices are int32
GENERATOR_STRIDE = 1_000_003
# keys of an algorithm's state_dict that belong to its rank (imitate's planner state and probe counters)
RANK_LOCAL_ALGO_KEYS = ("teacher", "probe_stats")


class DistributedError(RuntimeError):
    """The multi-process run cannot be set up as asked."""


def launched_by_torchrun() -> bool:
    return "RANK" in os.environ and "WORLD_SIZE" in os.environ and "LOCAL_RANK" in os.environ


def _pin_visible_gpu(local: int) -> str:
    """Restrict this process to the local-th GPU of those visible (CUDA_VISIBLE_DEVICES, else all) and
    return the new value. A rank without a GPU is left with none ("-1"): torch then sees no GPU."""
    visible = os.environ.get("CUDA_VISIBLE_DEVICES")
    if visible is None:
        pinned = str(local)
    else:
        ids = [v.strip() for v in visible.split(",") if v.strip()]
        pinned = ids[local] if local < len(ids) else "-1"
    os.environ["CUDA_VISIBLE_DEVICES"] = pinned
    return pinned


class World:
    """This process's place among the ranks, and the collectives the trainer and HAPPO call."""

    def __init__(self, rank: int, size: int, local_rank: int = 0, backend: str = "gloo"):
        self.rank, self.size, self.local_rank, self.backend = int(rank), int(size), int(local_rank), backend
        self.is_main = self.rank == 0

    # ------------------------------------------------------------------ set-up
    @classmethod
    def from_torchrun(cls, device: str, timeout_s: float = 1800.0) -> tuple["World", str]:
        """Join the process group torchrun set up: gloo for device cpu, NCCL for cuda (auto: cuda when
        torch sees a GPU). Returns (the World, the device string this rank trains on)."""
        rank, size, local = (int(os.environ[k]) for k in ("RANK", "WORLD_SIZE", "LOCAL_RANK"))
        name = str(device)
        pinned = os.environ.get("CUDA_VISIBLE_DEVICES")
        if name.startswith("cuda") or name == "auto":
            # Taichi's CUDA back end takes the first visible GPU and has no device argument, so each rank
            # sees only its own GPU (as cuda:0 for torch too); this must precede CUDA's initialisation
            pinned = _pin_visible_gpu(local)
        try:
            # whichever cuda index was named, the rank's own GPU is cuda:0 once pinned
            tdev = resolve_device("cuda" if name.startswith("cuda") else name)
        except DeviceError as exc:
            if not name.startswith("cuda"):
                raise DistributedError(str(exc)) from None
            raise DistributedError(f"device {device!r} was asked for but local rank {local} sees no CUDA GPU "
                                   f"(CUDA_VISIBLE_DEVICES={pinned!r}); use device=cpu, or at most as many "
                                   f"processes per node as GPUs") from None
        if tdev.type == "cuda":
            torch.cuda.set_device(0)
            backend, dev = "nccl", "cuda:0"
        else:
            backend, dev = "gloo", "cpu"
        if not dist.is_initialized():
            dist.init_process_group(backend, rank=rank, world_size=size,
                                    timeout=datetime.timedelta(seconds=timeout_s))
        return cls(rank, size, local, backend), dev

    def limit_threads(self, torch_threads: int) -> None:
        """Give this rank's Taichi kernels as many CPU threads as its torch (torchrun sets OMP_NUM_THREADS=1)."""
        threads = torch_threads or torch.get_num_threads()
        os.environ.setdefault("TI_CPU_MAX_NUM_THREADS", str(threads))

    def bind(self, algo) -> None:
        """Hook the algorithm's optimiser steps to this World and make its networks rank 0's."""
        if not hasattr(algo, "_apply") or not hasattr(algo, "update_actors"):
            raise DistributedError(f"torchrun training averages gradients in HAPPO._apply, which "
                                   f"algo.name={algo.cfg.algo.name} does not use (its optimiser steps are its "
                                   f"own); train it with a plain `python train.py`, or pick hct, happo, "
                                   f"happo_nc, mappo or imitate")
        algo.world = self
        with torch.no_grad():
            for module in self._modules(algo):
                for t in [*module.parameters(), *module.buffers()]:
                    dist.broadcast(t.data, 0)

    @staticmethod
    def _modules(algo):
        out = [*algo.actors, algo.critic]
        if getattr(algo, "value_norm", None) is not None:
            out.append(algo.value_norm)
        return out

    def first_episode(self) -> int:
        return self.rank * (EPISODE_SPACE // self.size)

    def generator_seed(self, seed: int) -> int:
        return (int(seed) + GENERATOR_STRIDE * self.rank) % 2**63

    # ------------------------------------------------------------------ collectives
    def average_gradients(self, module: torch.nn.Module) -> None:
        """Replace every parameter's gradient by its mean over the ranks (one all-reduce)."""
        params = [p for p in module.parameters() if p.requires_grad]
        grads = [p.grad if p.grad is not None else torch.zeros_like(p) for p in params]
        flat = torch.cat([g.reshape(-1) for g in grads])
        dist.all_reduce(flat)
        flat /= self.size
        at = 0
        for p, g in zip(params, grads):
            n = g.numel()
            if p.grad is None:
                p.grad = g
            p.grad.copy_(flat[at:at + n].view_as(g))
            at += n

    def sum_(self, t: torch.Tensor) -> torch.Tensor:
        dist.all_reduce(t)
        return t

    def all_gather_cat(self, t: torch.Tensor) -> torch.Tensor:
        """Every rank's `t` (same shape on all), concatenated in rank order along dim 0."""
        parts = [torch.empty_like(t) for _ in range(self.size)]
        dist.all_gather(parts, t.contiguous())
        return torch.cat(parts)

    def broadcast(self, obj):
        """Rank 0's `obj` on every rank."""
        box = [obj]
        dist.broadcast_object_list(box, src=0)
        return box[0]

    def gather(self, obj) -> list | None:
        """Every rank's `obj` as a list on rank 0 (CPU tensors), None on the others."""
        obj = _to_cpu(obj)
        out = [None] * self.size if self.is_main else None
        dist.gather_object(obj, out, dst=0)
        return out

    def decide_curriculum(self, curriculum, returns: list[float], wall_s: float) -> tuple[bool, float]:
        """Rank 0's curriculum observes every rank's finished-episode returns (rank 0's first, then rank 1's,
        ...); its decision, its state and rank 0's wall time reach every rank."""
        gathered = self.gather(list(returns))
        stepped = curriculum.observe([r for part in gathered for r in part]) if self.is_main else False
        stepped, state, wall_s = self.broadcast((stepped, curriculum.state_dict(), wall_s) if self.is_main else None)
        if not self.is_main:
            curriculum.load_state_dict(state)
        return bool(stepped), float(wall_s)

    def close(self) -> None:
        if dist.is_initialized():
            dist.destroy_process_group()


def _to_cpu(obj):
    if isinstance(obj, torch.Tensor):
        return obj.detach().cpu()
    if isinstance(obj, dict):
        return {k: _to_cpu(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return type(obj)(_to_cpu(v) for v in obj)
    return obj

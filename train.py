"""Train a policy: `python train.py --config configs/hct.yaml [key=value ...]` or `--resume runs/<name>`.

Writes runs/<train.name>/ (config.yaml, metrics.csv, curves.png, last.pt, best.pt); see
hmasar_ti/trainer.py for the loop, hmasar_ti/run_folder.py and hmasar_ti/checkpoint.py for the files,
and hmasar_ti/algorithms/ for HCT and the baselines.
`python train.py --export runs/<name>/best.pt models/<name>_<scenario>` writes the actor weights,
config and meta to model.pt there (small; what evaluate.py loads) with the run's config.yaml,
metrics.csv and curves.png beside it.

`torchrun --standalone --nproc_per_node K train.py --config FILE ...` (or `--resume RUN_DIR`) trains
with K processes, each stepping its own train.num_envs environments and averaging gradients at every
optimiser step; only rank 0 writes the run folder (hmasar_ti/distributed.py).
"""
from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

from hmasar_ti.atomic import atomic_write
from hmasar_ti.checkpoint import export_model, load_checkpoint
from hmasar_ti.config import ConfigError, load_config
from hmasar_ti.distributed import World, launched_by_torchrun
from hmasar_ti.trainer import resume, train


def export(checkpoint: str, model_dir: str) -> int:
    ckpt = load_checkpoint(checkpoint)
    out = Path(model_dir)
    out.mkdir(parents=True, exist_ok=True)
    export_model(ckpt, out / "model.pt")
    run = Path(ckpt["path"]).parent
    for name in ("config.yaml", "metrics.csv", "curves.png"):
        if (run / name).is_file():
            with open(run / name, "rb") as src:
                atomic_write(out / name, lambda f: shutil.copyfileobj(src, f))
    meta = ckpt.get("meta", {})
    print(f"wrote {out / 'model.pt'} ({(out / 'model.pt').stat().st_size / 1e6:.2f} MB): algo {ckpt['algo']}, "
          f"iteration {meta.get('iteration')}, {meta.get('env_steps')} env steps"
          + (f", curriculum E={meta.get('curriculum_E')}" if ckpt["config"]["curriculum"]["enabled"] else ""))
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", help="YAML config (configs/hct.yaml, configs/mappo.yaml, ...)")
    p.add_argument("--resume", metavar="RUN_DIR", help="continue the run in RUN_DIR from its last.pt")
    p.add_argument("--run-dir", help="run folder (default runs/<train.name>)")
    p.add_argument("--export", nargs=2, metavar=("CHECKPOINT", "MODEL_DIR"),
                   help="write CHECKPOINT's policy to MODEL_DIR/model.pt with its run's config, metrics and curves")
    p.add_argument("overrides", nargs="*", help="dotted.key=value overrides, e.g. train.total_steps=100000")
    args = p.parse_args(argv)
    if args.export:
        return export(*args.export)
    if bool(args.config) == bool(args.resume):
        p.error("give exactly one of --config FILE or --resume RUN_DIR")
    world = None
    try:
        if launched_by_torchrun():   # one process of a torchrun job: join its process group
            cfg = load_config(Path(args.resume) / "config.yaml" if args.resume else args.config, list(args.overrides))
            world, _ = World.from_torchrun(cfg.device)
            world.limit_threads(cfg.train.torch_threads)
        if args.resume:
            t = resume(args.resume, args.overrides, world=world)
        else:
            t = train(args.config, args.overrides, args.run_dir, world=world)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    finally:
        if world is not None:
            world.close()
    if world is not None and not world.is_main:
        return 0
    stage = (f"curriculum E={t.curriculum.e}{' (finished)' if t.curriculum.finished else ''}"
             if t.curriculum.enabled else "no curriculum")
    print(f"{t.run_dir}: {t.iteration} iterations, {t.env_steps} env steps, {stage}, {t.wall_s:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""A training run's folder `runs/<train.name>/`, as the main process writes it.

    config.yaml   the merged config
    metrics.csv   one row per logged iteration, the trainer's columns (`fields`)
    tb/           the same rows as TensorBoard scalars (train.tensorboard)
    curves.png    reward, success rate, curriculum E and the diagnostics panels against env steps

Checkpoints (last.pt, best.pt) lie beside them; hmasar_ti/checkpoint.py writes those.

On resume metrics.csv keeps the rows up to the checkpoint's iteration, and drops any row after it
or cut short by a kill; TensorBoard hides the events past the checkpoint's env steps.
"""
from __future__ import annotations

import csv
import io
import math
import os
from pathlib import Path

from .atomic import atomic_write, atomic_write_text
from .config import Config, save_config

# curves.png panels: (title, metrics.csv columns drawn in it; a trailing "_" matches every column with that prefix)
PANELS = [("mean episode reward", ["mean_reward", "window_R"]), ("success rate", ["success_rate"]),
          ("curriculum E", ["E"]), ("critic explained variance", ["explained_variance"]),
          ("grad norm before clipping", ["grad_norm_actor_", "grad_norm_critic"]),
          ("entropy per agent", ["entropy_agent_"]), ("approx-KL, clip fraction", ["approx_kl", "clip_fraction"]),
          ("eq. 10 factor by position", ["factor_mean_pos_", "factor_std_pos_"]),
          ("imitation accuracy", ["set_accuracy", "probe_set_accuracy", "accuracy", "probe_accuracy"]),
          ("learner alone", ["probe_success_rate"]), ("imitation loss", ["imitation_loss"])]


class RunFolder:
    """The run folder at `path` (created when absent), whose metrics rows have the columns `fields`."""

    def __init__(self, path: str | os.PathLike, fields: list[str]):
        self.path = Path(path)
        self.path.mkdir(parents=True, exist_ok=True)
        self.fields = fields
        self.tb = None

    @property
    def metrics_path(self) -> Path:
        return self.path / "metrics.csv"

    def start(self, cfg: Config) -> None:
        """A new run: config.yaml, and metrics.csv with its header alone."""
        save_config(cfg, self.path / "config.yaml")
        atomic_write_text(self.metrics_path, ",".join(self.fields) + "\n")

    def resume(self, cfg: Config, iteration: int) -> list[dict]:
        """A run resumed from the checkpoint of `iteration`: metrics.csv cut back to the rows up to it (a
        killed run may have logged past it), config.yaml rewritten. Returns the rows kept, as numbers."""
        rows = []
        if self.metrics_path.is_file():
            with open(self.metrics_path, newline="") as f:
                # a row cut short by a kill has missing fields (None): dropped with the rows past the checkpoint
                rows = [r for r in csv.DictReader(f)
                        if None not in r.values() and r["iteration"].isdigit() and int(r["iteration"]) <= iteration]
        buf = io.StringIO()
        w = csv.DictWriter(buf, self.fields, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
        atomic_write_text(self.metrics_path, buf.getvalue())
        save_config(cfg, self.path / "config.yaml")
        return [{k: _num(v) for k, v in r.items()} for r in rows]

    def open_tensorboard(self, purge_step: int | None = None) -> None:
        """train.tensorboard: every later `append` also writes its row as scalars to tb/ (`purge_step`:
        a resumed run's first step, which hides the events a killed run wrote past its checkpoint)."""
        self.tb = _tensorboard_writer(self.path / "tb", purge_step)

    def append(self, row: dict) -> None:
        """One metrics row (keys beyond `fields` ignored), to metrics.csv and TensorBoard."""
        with open(self.metrics_path, "a", newline="") as f:
            csv.DictWriter(f, self.fields, extrasaction="ignore").writerow(row)
            f.flush()
        if self.tb is not None:
            for k in self.fields:
                v = row.get(k)
                if k != "env_steps" and isinstance(v, (int, float)) and not isinstance(v, bool):
                    self.tb.add_scalar(f"train/{k}", v, global_step=row["env_steps"])

    def flush(self) -> None:
        if self.tb is not None:
            self.tb.flush()

    def plot(self, rows: list[dict], title: str) -> None:
        """curves.png of `rows`: every panel of PANELS whose columns hold a finite value."""
        if not rows:
            return
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        x = [r["env_steps"] for r in rows]

        def columns(spec):
            out = []
            for c in spec:
                out += [f for f in self.fields if (f.startswith(c) if c.endswith("_") else f == c)]
            return [c for c in dict.fromkeys(out)
                    if any(isinstance(r.get(c), (int, float)) and math.isfinite(r.get(c)) for r in rows)]

        panels = [(name, cols) for name, spec in PANELS if (cols := columns(spec))]
        ncol = 4
        nrow = -(-len(panels) // ncol)
        fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 3.2 * nrow), squeeze=False)
        for ax, (name, cols) in zip(axes.flat, panels):
            for c in cols:
                ax.plot(x, [r.get(c, float("nan")) if isinstance(r.get(c), (int, float)) else float("nan")
                            for r in rows], lw=1, label=c)
            if len(cols) > 1:
                ax.legend(fontsize=6)
            ax.set_xlabel("environment steps")
            ax.set_title(name)
            ax.grid(alpha=0.3)
        for ax in list(axes.flat)[len(panels):]:
            ax.axis("off")
        fig.suptitle(title)
        fig.tight_layout()
        try:
            atomic_write(self.path / "curves.png", lambda f: fig.savefig(f, dpi=80, format="png"))
        finally:
            plt.close(fig)


def _tensorboard_writer(log_dir: Path, purge_step: int | None = None):
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError as exc:
        raise ImportError(f"train.tensorboard=true needs the tensorboard package ({exc}); "
                          f"install the marl extra: pip install -e \".[marl]\"") from None
    return SummaryWriter(log_dir=str(log_dir), purge_step=purge_step, flush_secs=30)


def _num(v: str):
    try:
        f = float(v)
    except (TypeError, ValueError):
        return v
    return int(f) if f.is_integer() and "." not in str(v) and "e" not in str(v).lower() else f

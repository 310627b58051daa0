"""train.py's main under torchrun, recording this rank's parameters after every iteration.

tests/test_distributed.py launches `torchrun --standalone --nproc_per_node 2 tests/dist_worker.py OUT
train.py-arguments...`; each rank writes OUT/rank<r>.pt: a list of (iteration, parameters_vector,
the env's episode indices) after every iteration of this launch."""
from __future__ import annotations

import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import torch  # noqa: E402

import train  # noqa: E402
from hmasar_ti.trainer import Trainer  # noqa: E402

out = Path(sys.argv[1])
rank = int(os.environ["RANK"])
records = []
_iterate = Trainer.iterate


def iterate(self):
    row = _iterate(self)
    records.append((self.iteration, self.algo.parameters_vector().clone(), self.env.episode.clone()))
    torch.save(records, out / f"rank{rank}.pt")
    return row


Trainer.iterate = iterate
sys.exit(train.main(sys.argv[2:]))

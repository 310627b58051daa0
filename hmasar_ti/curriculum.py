"""The step-limit curriculum of HCT (paper §IV-B eqs. 3-4, §V).

Training starts with E = E_min. After every iteration (the paper's "epoch") `record` gets that
iteration's mean reward; M counts the iterations since the best one so far. When M reaches
`patience`, E <- min(E + E_min, E_max) (eq. 3), M restarts at 0, and each episode's step limit t is
drawn from the integers of the open interval (E - E_min/2, min(E + E_min/2, E_max)) (eq. 4).

Choices where the paper is loose or silent:
- "M > 100" (eq. 3) and "does not surpass the best of the previous 200 epochs" (§V) disagree; the
  window is `patience` and E steps up on the iteration at which M == patience, i.e. after `patience`
  consecutive iterations that did not beat the best.
- "Improves" means strictly greater than the best so far.
- When E steps up the best reward is forgotten (`reset_best_on_step`): longer episodes change the
  reward's scale, so a best from the previous stage says nothing about this one. The stage's first
  iteration then becomes its best.
- Training is `finished` when E has reached E_max and one more patience window has run out there
  (the paper: "concludes once E exceeds 250").
- If the open interval holds no integer (E_min <= 2 at E = E_max) the limit is E itself.
- Disabled (baselines without curriculum): t = `max_steps` always, and `finished` stays false.
"""
from __future__ import annotations

import math

import torch


class Curriculum:
    def __init__(self, e_min: int = 10, e_max: int = 250, patience: int = 100,
                 reset_best_on_step: bool = True, enabled: bool = True, max_steps: int = 250):
        if e_min < 1 or e_max < e_min:
            raise ValueError(f"curriculum needs 1 <= e_min <= e_max, got e_min={e_min}, e_max={e_max}")
        if patience < 1:
            raise ValueError(f"curriculum patience must be >= 1, got {patience}")
        if max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, got {max_steps}")
        self.e_min, self.e_max, self.patience = int(e_min), int(e_max), int(patience)
        self.reset_best_on_step = bool(reset_best_on_step)
        self.enabled = bool(enabled)
        self.max_steps = int(max_steps)
        self.e = self.e_min            # the paper's E
        self.best: float | None = None  # R_max of the current stage
        self.stale = 0                 # the paper's M
        self.iterations = 0
        self.finished = False

    @classmethod
    def from_config(cls, cfg) -> "Curriculum":
        """From a full config: `cfg.curriculum` plus `cfg.env.max_steps` for the disabled mode."""
        c = cfg["curriculum"]
        return cls(e_min=c["e_min"], e_max=c["e_max"], patience=c["patience"],
                   reset_best_on_step=c["reset_best_on_step"], enabled=c["enabled"],
                   max_steps=cfg["env"]["max_steps"])

    def record(self, mean_reward: float) -> bool:
        """Account one finished iteration; returns True when E stepped up (or training finished)."""
        mean_reward = float(mean_reward)
        if not math.isfinite(mean_reward):
            raise ValueError(f"curriculum got a non-finite mean reward {mean_reward}; "
                             "record only iterations whose reward was measured")
        self.iterations += 1
        if self.best is None or mean_reward > self.best:
            self.best, self.stale = mean_reward, 0
        else:
            self.stale += 1
        if not self.enabled or self.finished or self.stale < self.patience:
            return False
        if self.e >= self.e_max:
            self.finished = True
        else:
            self.e = min(self.e + self.e_min, self.e_max)                  # eq. 3
        self.stale = 0
        if self.reset_best_on_step:
            self.best = None
        return True

    def step_limit_range(self) -> tuple[int, int]:
        """Inclusive integer bounds (lo, hi) of t, lo <= hi (eq. 4); (max_steps, max_steps) when disabled."""
        if not self.enabled:
            return self.max_steps, self.max_steps
        # in half-steps, so E_min / 2 stays exact for odd E_min
        low2 = 2 * self.e - self.e_min                                     # 2 * (E - E_min/2)
        high2 = min(2 * self.e + self.e_min, 2 * self.e_max)               # 2 * min(E + E_min/2, E_max)
        lo = low2 // 2 + 1                                                 # smallest integer > low
        hi = -(-high2 // 2) - 1                                            # largest integer < high
        lo = max(lo, 1)
        if lo > hi:
            lo = hi = max(1, min(self.e, self.e_max))
        return lo, hi

    def sample_step_limits(self, n: int, generator: torch.Generator | None = None) -> torch.Tensor:
        """n step limits t drawn uniformly from step_limit_range(), int64 (n,)."""
        lo, hi = self.step_limit_range()
        return torch.randint(lo, hi + 1, (n,), generator=generator)

    def state_dict(self) -> dict:
        return {"enabled": self.enabled, "e": self.e, "best": self.best, "stale": self.stale,
                "iterations": self.iterations, "finished": self.finished,
                "e_min": self.e_min, "e_max": self.e_max, "patience": self.patience}

    def load_state_dict(self, state: dict) -> None:
        """Restore the progress; the hyperparameters stay those of the constructor (the config's)."""
        if bool(state["enabled"]) != self.enabled:
            raise ValueError(f"curriculum state was saved with enabled={state['enabled']}, "
                             f"this run has enabled={self.enabled}")
        e = int(state["e"])
        if not self.e_min <= e <= self.e_max:
            raise ValueError(f"saved curriculum E={e} lies outside this run's [{self.e_min}, {self.e_max}]")
        self.e = e
        self.best = None if state["best"] is None else float(state["best"])
        self.stale = int(state["stale"])
        self.iterations = int(state["iterations"])
        self.finished = bool(state["finished"])

    def __repr__(self) -> str:
        lo, hi = self.step_limit_range()
        return (f"Curriculum(E={self.e}, t in [{lo}, {hi}], M={self.stale}/{self.patience}, "
                f"best={self.best}, finished={self.finished}, enabled={self.enabled})")

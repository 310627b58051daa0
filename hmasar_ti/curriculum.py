"""The step-limit curriculum of HCT (paper §IV-B eqs. 3-4, §V).

Training starts with E = E_min. After every iteration (the paper's "epoch") `observe` gets the returns
of the episodes that finished in it. R of eqs. 3-4 is the mean return of the last `window` finished
episodes of the current stage, and an iteration counts (`record(R)`) only once the window holds that
many: at E >= 200 an iteration of 64 environments x 32 steps ends 2-3 episodes, so the mean of one
iteration's episodes is noise, and a stage would advance on noise (the first shipped run's stages lasted
16 iterations on average, as i.i.d. noise predicts). `window: 0` restores that per-iteration mean.
M counts the counted iterations since the best one so far. When M reaches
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

import collections
import math

import torch


class Curriculum:
    def __init__(self, e_min: int = 10, e_max: int = 250, patience: int = 200,
                 reset_best_on_step: bool = True, enabled: bool = True, max_steps: int = 250, window: int = 128,
                 e_start: int = 0):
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
        if window < 0:
            raise ValueError(f"curriculum window must be >= 0 (0 = one iteration's mean), got {window}")
        self.window = int(window)
        self.returns: collections.deque = collections.deque(maxlen=max(self.window, 1))  # this stage's last episodes
        if e_start and not self.e_min <= e_start <= self.e_max:
            raise ValueError(f"curriculum e_start={e_start} must be 0 (= e_min) or within [e_min, e_max] = "
                             f"[{self.e_min}, {self.e_max}]")
        self.e = int(e_start) if e_start else self.e_min   # the paper's E (a warm start may begin further on)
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
                   max_steps=cfg["env"]["max_steps"], window=c["window"], e_start=c["e_start"])

    def observe(self, returns) -> bool:
        """Account one iteration from the returns of the episodes that finished in it (any iterable of
        floats, in the order they finished); returns True when E stepped up (or training finished).

        The iteration counts toward patience only once the stage's window is full; then R = the
        window's mean. With window 0, R = the mean of this iteration's episodes (none: not counted)."""
        returns = [float(r) for r in returns]
        if self.window == 0:
            return self.record(sum(returns) / len(returns)) if returns else False
        self.returns.extend(returns)
        if len(self.returns) < self.window:
            return False
        stepped = self.record(sum(self.returns) / len(self.returns))
        if stepped:
            self.returns.clear()        # the next stage's R: its own episodes only (the trainer drops the
                                        # returns of episodes that started before the step-up)
        return stepped

    @property
    def window_full(self) -> bool:
        """R is measured on a full window (always with window 0: then R is one iteration's mean)."""
        return self.window == 0 or len(self.returns) >= self.window

    @property
    def window_mean(self) -> float | None:
        """R of the current stage's window (None until it holds an episode)."""
        return sum(self.returns) / len(self.returns) if self.returns else None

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
                "e_min": self.e_min, "e_max": self.e_max, "patience": self.patience,
                "window": self.window, "returns": list(self.returns)}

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
        self.returns.clear()
        self.returns.extend(float(r) for r in state.get("returns", []))

    def __repr__(self) -> str:
        lo, hi = self.step_limit_range()
        return (f"Curriculum(E={self.e}, t in [{lo}, {hi}], M={self.stale}/{self.patience}, "
                f"best={self.best}, window {len(self.returns)}/{self.window}, finished={self.finished}, "
                f"enabled={self.enabled})")

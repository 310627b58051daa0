"""Running normalisation of the critic's targets (HARL's ValueNorm, used by its HAPPO and MAPPO).

The critic learns R normalised by a running mean and variance of all returns seen so far, so
eq. 11's clip c and eq. 12's delta act on a scale that does not depend on the reward's size or
on the curriculum's episode length. Values are denormalised before they enter GAE.

    mean_k   = beta * mean_{k-1}   + (1 - beta) * mean(x_k)
    sq_k     = beta * sq_{k-1}     + (1 - beta) * mean(x_k^2)
    debias_k = beta * debias_{k-1} + (1 - beta)
    mu = mean_k / debias_k,  var = max(sq_k / debias_k - mu^2, 1e-2)

With beta close to 1 the debiased statistics are the plain average over all updates so far.
"""
from __future__ import annotations

import torch
import torch.nn as nn


class ValueNorm(nn.Module):
    def __init__(self, beta: float = 0.99999, eps: float = 1e-5, min_var: float = 1e-2):
        super().__init__()
        self.beta, self.eps, self.min_var = beta, eps, min_var
        self.register_buffer("running_mean", torch.zeros((), dtype=torch.float64))
        self.register_buffer("running_mean_sq", torch.zeros((), dtype=torch.float64))
        self.register_buffer("debiasing_term", torch.zeros((), dtype=torch.float64))

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        x = x.detach().double()
        b = self.beta
        self.running_mean.mul_(b).add_((1 - b) * x.mean())
        self.running_mean_sq.mul_(b).add_((1 - b) * (x * x).mean())
        self.debiasing_term.mul_(b).add_(1 - b)

    def mean_var(self) -> tuple[torch.Tensor, torch.Tensor]:
        d = self.debiasing_term.clamp(min=self.eps)
        mean = self.running_mean / d
        var = (self.running_mean_sq / d - mean * mean).clamp(min=self.min_var)
        return mean, var

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        mean, var = self.mean_var()
        return ((x - mean) / var.sqrt()).to(x.dtype)

    def denormalize(self, x: torch.Tensor) -> torch.Tensor:
        mean, var = self.mean_var()
        return (x * var.sqrt() + mean).to(x.dtype)

"""Exploration noise that is correlated in time, for a SAC fine-tune's collection (`finetune.probe.noise_correlation`).

SAC's collection draws a fresh ε ~ N(0, I) at every step. A window-level style (an action change, an
action's magnitude, over 40 steps) then moves under exploration only by the mean of 40 independent draws.
Here ε follows an AR(1) process, ε_t = ρ ε_{t−1} + √(1 − ρ²) ξ_t, ξ_t ~ N(0, I): each ε_t is still
N(0, I), so every action is drawn from the actor's own tanh-Gaussian and the SAC loss, which never sees
the noise, is unchanged; only which windows the buffer holds changes (as colored-noise exploration does,
Eberhard et al., ICLR 2023). ρ = 0 is the white noise of `TanhGaussianSampler`. The process runs on
across episode ends: its marginal is the same at a reset.
"""

from __future__ import annotations

import math

import torch
from tensordict.nn import TensorDictModule
from torch import nn

from styleshot.algos.common import TanhGaussianSampler, safetanh_noeps


class CorrelatedTanhGaussianSampler(nn.Module):
    """`TanhGaussianSampler` with AR(1) noise of correlation `correlation` from one step to the next."""

    def __init__(self, sampler: TanhGaussianSampler, correlation: float, generator: torch.Generator | None = None):
        super().__init__()
        if not 0.0 <= correlation < 1.0:
            raise ValueError(f"the noise correlation must lie in [0, 1), got {correlation}")
        self.net, self.affine = sampler.net, sampler.affine
        self.register_buffer("center", sampler.center.clone())
        self.register_buffer("half_range", sampler.half_range.clone())
        self.correlation, self.innovation = correlation, math.sqrt(1.0 - correlation ** 2)
        self.generator = generator
        self.noise: torch.Tensor | None = None  # ε_{t−1}; not a buffer, so weight syncs never touch it

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        loc, scale = self.net(observation)
        fresh = torch.randn(loc.shape, generator=self.generator, dtype=loc.dtype, device=loc.device)
        if self.noise is None or self.noise.shape != loc.shape:
            self.noise = fresh  # the first step: a stationary start
        else:
            self.noise = self.correlation * self.noise + self.innovation * fresh
        action = safetanh_noeps(loc + scale * self.noise)
        return self.center + self.half_range * action if self.affine else action


def correlated_collector(collector, correlation: float, policy: TensorDictModule, **kwargs):
    """`collector` (a partial Collector) run with `policy`'s sampler drawing AR(1) noise of `correlation`."""
    sampler = CorrelatedTanhGaussianSampler(policy.module, correlation)
    return collector(policy=TensorDictModule(sampler, in_keys=list(policy.in_keys), out_keys=list(policy.out_keys)),
                     **kwargs)

"""Exploration noise correlated in time (styleshot.algos.exploration): the actor's own marginal, an AR(1) in time."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from styleshot.algos.exploration import CorrelatedTanhGaussianSampler
from styleshot.algos.common import TanhGaussianSampler


class FixedGaussian(nn.Module):
    """An actor network whose Gaussian is N(0, 0.2) for every observation (a small scale: tanh is near-linear)."""

    def forward(self, observation):
        shape = (*observation.shape[:-1], 3)
        return torch.zeros(shape), torch.full(shape, 0.2)


def draw(correlation: float, steps: int = 20_000) -> torch.Tensor:
    """`steps` actions of the correlated sampler, seeded, in a (steps, 3) tensor."""
    base = TanhGaussianSampler(FixedGaussian(), -torch.ones(3), torch.ones(3))
    sampler = CorrelatedTanhGaussianSampler(base, correlation, generator=torch.Generator().manual_seed(0))
    return torch.stack([sampler(torch.zeros(11)) for _ in range(steps)])


def lag_one_correlation(actions: torch.Tensor) -> float:
    x = actions - actions.mean(0)
    return float((x[1:] * x[:-1]).mean() / (x * x).mean())


@pytest.mark.parametrize("correlation", [0.0, 0.5, 0.95])
def test_the_noise_keeps_the_actors_marginal_and_has_the_asked_correlation(correlation):
    actions = draw(correlation)
    noise = torch.atanh(actions) / 0.2  # the standard-normal draw behind each action
    assert noise.std().item() == pytest.approx(1.0, abs=0.06)  # each step is still the actor's N(0, 1)
    assert noise.mean().abs().item() < 0.1
    assert lag_one_correlation(noise) == pytest.approx(correlation, abs=0.03)


def test_correlated_noise_makes_collected_actions_change_less_step_to_step():
    white, correlated = draw(0.0, 5_000), draw(0.95, 5_000)
    change = lambda a: ((a[1:] - a[:-1]) ** 2).sum(-1).mean().item()  # the smooth style's statistic
    assert change(correlated) < 0.15 * change(white)  # about 2(1 − ρ)σ² against 2σ²: a twentieth


def test_a_correlation_of_one_or_more_is_refused():
    base = TanhGaussianSampler(FixedGaussian(), -torch.ones(3), torch.ones(3))
    with pytest.raises(ValueError, match="must lie in"):
        CorrelatedTanhGaussianSampler(base, 1.0)

"""The multi-task policy's style reward (the paper's Table 2 / Figs. 5–6 baseline): toward each episode's own
target, with the target in what the networks read.

At every reset a target z is drawn per sub-env (`TargetDraws`: a named target, a single style's 0.95 / 0.05
vector or one of the pairs, with probability `named_share`, else a Dirichlet(1) draw); `observation_style` is
[observation, z]; each full window is paid α · cos²(ẑ, z of the step that ends it). `FixedTarget` holds z at
one target, for a zero-shot grade or a fine-tune started from the multi-task policy.
"""

from __future__ import annotations

import itertools

import numpy as np
import torch
from tensordict import TensorDictBase

from styleshot.reward.transform import OBSERVATION_STYLE, StyleReward, episode_starts
from styleshot.styles import normalise, single_style_vector


def named_targets(styles) -> torch.Tensor:
    """The env's named targets, unit L2 norm: each single style (0.95 / 0.05) and each pair (two one-hots)."""
    singles = [single_style_vector(s, styles) for s in styles]
    pairs = [[1.0 if k in pair else 0.0 for k in range(len(styles))] for pair in itertools.combinations(range(len(styles)), 2)]
    return torch.tensor(np.array([normalise(v, styles) for v in singles + pairs]), dtype=torch.float32)


class TargetDraws:
    """Per-episode targets [n, d] (unit L2 norm): a named target with probability `named_share`, else Dirichlet(1)."""

    def __init__(self, styles, named_share: float, seed: int):
        self.named, self.named_share, self.dim = named_targets(styles), float(named_share), len(styles)
        self.generator = torch.Generator().manual_seed(seed)

    def __call__(self, n: int) -> torch.Tensor:
        dirichlet = -torch.log(torch.rand(n, self.dim, generator=self.generator).clamp_min(1e-12))  # Gamma(1) draws
        out = dirichlet / dirichlet.norm(dim=-1, keepdim=True)
        named = torch.rand(n, generator=self.generator) < self.named_share
        out[named] = self.named[torch.randint(len(self.named), (int(named.sum()),), generator=self.generator)]
        return out


class FixedTarget:
    """`TargetDraws`' interface for one target: every episode is asked for `target` (a zero-shot grade)."""

    def __init__(self, target):
        target = torch.as_tensor(np.asarray(target, dtype=np.float32)).flatten()
        self.target = target / target.norm()

    def __call__(self, n: int) -> torch.Tensor:
        return self.target.expand(n, -1).clone()


class ConditionedStyleReward(StyleReward):
    """The style reward toward each episode's own target, and the observation that names it: at every reset a
    target z is drawn per sub-env; `observation_style` is [observation, z]; each full window is paid
    α · cos²(ẑ, z of the step that ends it). Batch scoring (the window's ẑ as `StyleReward` computes it)."""

    def __init__(self, embed, draws, window: int = 40, alpha: float = 0.4):
        super().__init__(embed, draws(1)[0], window, alpha=alpha, kind="cos2", scoring="batch")
        self.observe = True  # the networks read observation_style (observed_dim: the target's d columns)
        self.draws, self._z = draws, None

    def training_state(self) -> dict:
        """The targets' draw stream: what a resumed multi-task build continues."""
        generator = getattr(self.draws, "generator", None)
        return {"generator": generator.get_state() if generator is not None else None}

    def load_training_state(self, state: dict) -> None:
        if state.get("generator") is not None:
            self.draws.generator.set_state(state["generator"])

    def _conditioned(self, td: TensorDictBase) -> None:
        shape = td.batch_size
        td.set(OBSERVATION_STYLE, torch.cat([td[self.obs_key], self._z.reshape(*shape, -1).to(td[self.obs_key])], -1))

    def _reset(self, tensordict, tensordict_reset):
        n = int(np.prod(tensordict_reset.batch_size)) if len(tensordict_reset.batch_size) else 1
        mask = tensordict.get("_reset", None) if tensordict is not None else None
        if self._z is None or self._z.shape[0] != n or mask is None:
            self._z = self.draws(n)
        else:
            mask = mask.reshape(-1)
            self._z[mask] = self.draws(int(mask.sum()))
        out = super()._reset(tensordict, tensordict_reset)
        self._conditioned(out)
        return out

    def _step(self, tensordict, next_tensordict):
        out = super()._step(tensordict, next_tensordict)  # batch scoring: placeholders
        self._conditioned(out)
        return out

    def pay(self, z_hat: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
        """α · cos²(ẑ, z) row by row; 0 where ẑ is all zeros (the window has not filled)."""
        return self.alpha * torch.nn.functional.cosine_similarity(z_hat, targets, dim=-1, eps=1e-12).square()

    @torch.no_grad()
    def score_batch(self, batch: TensorDictBase) -> TensorDictBase:
        """`StyleReward.score_batch`'s ẑ, paid against the target each step was taken under."""
        super().score_batch(batch)
        d = self.target.shape[0]
        batch["next"].set("style_reward", self.pay(batch["next", "style_vector"], batch[OBSERVATION_STYLE][..., -d:]).unsqueeze(-1))
        return batch

    @torch.no_grad()
    def relabel_sequence(self, obs, act, done, chunk: int = 4096):
        """The base's replayed transitions: a target drawn per episode, each step paid against it; what the
        networks read after each step is that target (the replay's first step of an episode reads zeros)."""
        _, z_hat = super().relabel_sequence(obs, act, done, chunk)
        episode = torch.cumsum(episode_starts(done).long(), 0) - 1
        targets = self.draws(int(episode.max()) + 1)[episode]
        return self.pay(z_hat, targets).unsqueeze(-1), targets


def zero_shot_observer(cfg, reward_disc, target):
    """What a graded episode of the multi-task policy needs: the transform that holds z at `target`."""
    return lambda: ConditionedStyleReward(reward_disc.embed, FixedTarget(target), cfg.reward.window, cfg.reward.alpha)

"""`reward.credit`: each action's own share of the window's style score, paid at its step.

The paper's style reward at step t is S(W_t), the score of the window of the last L steps. One action
moves it by a 1/L share, in each of the L windows it belongs to, and that share is buried under the
variation of the other L − 1 actions, which the critic cannot see (experiments/history.md, "What the style reward
asks of one action": 0.004 per action against 0.75 between styles). A difference reward (Wolpert and
Tumer's, the counterfactual baseline of COMA) isolates it: the same window with a_t replaced by a
default action ā_t, here the mean of the window's other actions, is scored too, and

    style_reward_t = S(W_t) + c · L · [S(W_t) − S(W_t with a_t → ā_t)].

The bracket is the change in the window's score that a_t made, as the last of its actions; L times it
stands for its effect on all L windows it enters; c (`reward.credit`) weighs it. The second score
does not depend on a_t, so the bracket has the first term's dependence on a_t with the other actions'
variation taken out: an action that moves the window toward the target earns at once. c = 0 is the
paper's reward. The observation before a_t is in W_t and its consequences are not, so the
counterfactual window changes the action alone.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torch import Tensor

from styleshot.choices import Scoring
from styleshot.reward import StyleReward, StyleTraining, episode_starts, style_reward


class CreditedStyleReward(StyleReward):
    """`StyleReward` (batch scoring, one agent's own (observation, action)) whose reward adds
    `credit` · L · [S(W_t) − S(W_t with a_t → the mean of the window's other actions)]."""

    def __init__(self, *args, credit: float = 1.0, **kwargs):
        super().__init__(*args, **kwargs)
        if self.scoring != Scoring.batch or self.observe or self.agent is not None or self.obs_after_step:
            raise ValueError("reward.credit scores batches of one agent's (observation, action) windows.")
        if credit < 0:
            raise ValueError(f"reward.credit must be 0 or more, got {credit}.")
        self.credit = float(credit)
        self.last_scores: dict = {}  # the last scored batch's per-step means of the paper's score and the credit term

    def credited(self, obs: Tensor, act: Tensor, score: Tensor) -> Tensor:
        """Windows obs [N, L, D], act [N, L, A] whose paper score is `score` [N]: score + the credit term."""
        default = act.clone()
        default[:, -1] = act[:, :-1].mean(dim=1)
        without = style_reward(self.embed(obs, default).to(score), self.target, self.kind, self.alpha)
        return score + self.credit * self.window * (score - without)

    # score_batch and relabel_sequence cut the same windows as StyleReward's again rather than through a shared
    # hook in styleshot.reward: that module is in the experts' code fingerprint, so a hook there rebuilds the chain.
    @torch.no_grad()
    def score_batch(self, batch: TensorDictBase) -> TensorDictBase:
        carry = self._carry  # the previous batch's last L − 1 steps, before the paper's scoring moves it on
        self.last_scores = {"train/style_score": 0.0, "train/style_credit": 0.0}  # until a window fills
        super().score_batch(batch)
        td = batch if batch.ndim == 2 else batch.unsqueeze(0)
        obs, act = self._pair(td[self.obs_key], td[self.action_key], td.shape)
        if carry is None or carry[0].shape[0] != obs.shape[0]:
            carry = (obs.new_zeros(obs.shape[0], self.window - 1, obs.shape[-1]),
                     act.new_zeros(act.shape[0], self.window - 1, act.shape[-1]))
        full = td["next", "step_count"].reshape(td.shape) >= self.window
        if not full.any():
            return batch
        windows = lambda seq, new: torch.cat([seq, new], 1).unfold(1, self.window, 1).movedim(-1, 2)[full]  # noqa: E731
        paper = batch["next", "style_reward"].reshape(td.shape)
        reward = paper.clone()
        reward[full] = self.credited(windows(carry[0], obs), windows(carry[1], act), paper[full])
        batch["next"].set("style_reward", reward.reshape(*batch.shape, 1))
        self.last_scores = {"train/style_score": paper.mean().item(), "train/style_credit": (reward - paper).mean().item()}
        return batch

    @torch.no_grad()
    def relabel_sequence(self, obs: Tensor, act: Tensor, done: Tensor, chunk: int = 4096) -> tuple[Tensor, None]:
        """The credited reward [T, 1] of a stored single-env sequence (the base's replayed transitions)."""
        reward = super().relabel_sequence(obs, act, done, chunk)[0].squeeze(-1)
        obs, act = obs.to(torch.float32), act.to(torch.float32)
        index = torch.arange(reward.shape[0])
        first = torch.cummax(torch.where(episode_starts(done), index, torch.zeros_like(index)), 0).values
        ends = torch.nonzero(index - first + 1 >= self.window).flatten()
        offsets = torch.arange(-self.window + 1, 1)
        for part in ends.split(chunk):
            rows = part[:, None] + offsets
            reward[part] = self.credited(obs[rows], act[rows], reward[part])
        return reward.unsqueeze(-1), None


def style_training(transform: StyleReward) -> type[StyleTraining]:
    """The `StyleTraining` that goes with `transform`: the credited one logs its two parts."""
    return CreditedStyleTraining if isinstance(transform, CreditedStyleReward) else StyleTraining


class CreditedStyleTraining(StyleTraining):
    """`StyleTraining` that also logs the paper's score and the credit term of each batch
    (`train/style_score`, `train/style_credit`; `train/style_reward` is their sum, what the loss reads)."""

    def start_iteration(self, iteration: int, batch: TensorDictBase) -> tuple[float, dict]:
        weight, metrics = super().start_iteration(iteration, batch)
        return weight, metrics | self.transform.last_scores

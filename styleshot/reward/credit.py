"""`finetune.probe.credit`: each action's own share of the window's style score, paid at its step.

The paper's style reward at step t is S(W_t), the score of the window of the last L steps. One action
moves it by a 1/L share, in each of the L windows it belongs to, and that share is buried under the
variation of the other L − 1 actions, which the critic cannot see (experiments/history.md, "What the style reward
asks of one action": 0.004 per action against 0.75 between styles). A difference reward (Wolpert and
Tumer's, the counterfactual baseline of COMA) isolates it: the same window with a_t replaced by a
default action ā_t, here the mean of the window's other actions, is scored too, and

    style_reward_t = S(W_t) + c · L · [S(W_t) − S(W_t with a_t → ā_t)].

The bracket is the change in the window's score that a_t made, as the last of its actions; L times it
stands for its effect on all L windows it enters; c (`finetune.probe.credit`) weighs it. The second score
does not depend on a_t, so the bracket has the first term's dependence on a_t with the other actions'
variation taken out: an action that moves the window toward the target earns at once. c = 0 is the
paper's reward. The observation before a_t is in W_t and its consequences are not, so the
counterfactual window changes the action alone.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torch import Tensor

from styleshot import StyleshotError
from styleshot.choices import Scoring
from styleshot.config import observes
from styleshot.reward.training import StyleTraining
from styleshot.reward.transform import StyleReward, style_reward


class CreditedStyleReward(StyleReward):
    """`StyleReward` (batch scoring, one agent's own (observation, action)) whose reward adds
    `credit` · L · [S(W_t) − S(W_t with a_t → the mean of the window's other actions)]."""

    def __init__(self, *args, credit: float = 1.0, **kwargs):
        super().__init__(*args, **kwargs)
        if self.scoring != Scoring.batch or self.observe or self.agent is not None or self.obs_after_step:
            raise ValueError("finetune.probe.credit scores batches of one agent's (observation, action) windows.")
        if credit < 0:
            raise ValueError(f"finetune.probe.credit must be 0 or more, got {credit}.")
        self.credit = float(credit)
        self.last_scores: dict = {}  # the last scored batch's per-step means of the paper's score and the credit term
        self._paper = None  # the paper's score of the windows last paid

    def credited(self, obs: Tensor, act: Tensor, score: Tensor) -> Tensor:
        """Windows obs [N, L, D], act [N, L, A] whose paper score is `score` [N]: score + the credit term."""
        default = act.clone()
        default[:, -1] = act[:, :-1].mean(dim=1)
        without = style_reward(self.embed(obs, default).to(score), self.target, self.kind, self.alpha)
        return score + self.credit * self.window * (score - without)

    def window_reward(self, z: Tensor, obs: Tensor, act: Tensor) -> Tensor:
        """The paper's score of each full window plus its last action's credit term (both scoring paths and the
        relabeled base transitions pay through here); the paper's part is kept for the batch's log."""
        self._paper = super().window_reward(z, obs, act)
        return self.credited(obs, act, self._paper)

    @torch.no_grad()
    def score_batch(self, batch: TensorDictBase) -> TensorDictBase:
        """`StyleReward.score_batch`, then the batch's per-step means of the paper's score and the credit term."""
        self._paper = None
        super().score_batch(batch)
        self.last_scores = {"train/style_score": 0.0, "train/style_credit": 0.0}  # until a window fills
        if self._paper is None:
            return batch
        td = batch if batch.ndim == 2 else batch.unsqueeze(0)
        full = td["next", "step_count"].reshape(td.shape) >= self.window
        reward = batch["next", "style_reward"].reshape(td.shape)
        paper = torch.zeros_like(reward)
        paper[full] = self._paper
        self.last_scores = {"train/style_score": paper.mean().item(), "train/style_credit": (reward - paper).mean().item()}
        return batch


def style_training(transform: StyleReward) -> type[StyleTraining]:
    """The `StyleTraining` that goes with `transform`: the credited one logs its two parts."""
    return CreditedStyleTraining if isinstance(transform, CreditedStyleReward) else StyleTraining


class CreditedStyleTraining(StyleTraining):
    """`StyleTraining` that also logs the paper's score and the credit term of each batch
    (`train/style_score`, `train/style_credit`; `train/style_reward` is their sum, what the loss reads)."""

    def start_iteration(self, iteration: int, batch: TensorDictBase) -> tuple[float, dict]:
        weight, metrics = super().start_iteration(iteration, batch)
        return weight, metrics | self.transform.last_scores


def check_credit(cfg) -> None:
    """finetune.probe.credit: 0 or more; above 0, on batch-scored windows of one Hopper or point agent, without the task constraint."""
    credit = cfg.finetune.probe.credit
    if credit < 0:
        raise StyleshotError(f"finetune.probe.credit must be 0 or more (0: the paper's reward), got {credit}.")
    if not credit:
        return
    if cfg.env.name == "overcooked" or cfg.reward.scoring != "batch" or observes(cfg):
        raise StyleshotError("finetune.probe.credit scores a single agent's windows once per batch: it needs env=hopper (or point), "
                             "reward.scoring=batch and no reward.observe_style or finetune.probe.observe_features or observe_action.")
    if cfg.finetune.probe.task_constraint:
        raise StyleshotError("finetune.probe.credit and finetune.probe.task_constraint cannot be combined: set one of them.")

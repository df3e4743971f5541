"""GAIL's reward for a SAC fine-tune (`baseline=gail`, beyond the paper): adversarial imitation of (s, a) pairs.

A discriminator D(s, a) ∈ (0, 1), the probability that a pair is the expert's, is trained with TorchRL's
`GAILLoss` (binary cross-entropy, expert pairs labelled 1, the policy's 0; a gradient penalty on pairs
mixed between the two). `GAILReward` takes the place of the style reward in the fine-tune: it is a
`StyleReward` that scores each collected batch by first training D on it against as many expert pairs,
then paying every step α · D(s, a), in [0, α] as α · cos² is, so the same schedule weighs it (Eq. 3).
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.modules import MLP
from torchrl.objectives import GAILLoss

from styleshot import StyleshotError
from styleshot.config import observes
from styleshot.reward.transform import StyleReward


def make_gail_discriminator(obs_dim: int, act_dim: int, hidden_sizes) -> TensorDictModule:
    """D(s, a): an MLP on [observation, action] ending in a sigmoid (GAILLoss's BCE reads probabilities)."""
    net = nn.Sequential(MLP(in_features=obs_dim + act_dim, out_features=1, num_cells=list(hidden_sizes),
                            activation_class=nn.ReLU), nn.Sigmoid())

    class PairNet(nn.Module):
        def __init__(self):
            super().__init__()
            self.net = net

        def forward(self, observation, action):
            return self.net(torch.cat([observation, action], -1))

    return TensorDictModule(PairNet(), in_keys=["observation", "action"], out_keys=["d_logits"])


class GAILReward(StyleReward):
    """The fine-tune's reward transform for GAIL: batch scoring, each batch training D first (see module)."""

    def __init__(self, expert_obs: torch.Tensor, expert_act: torch.Tensor, target, *, alpha: float, hidden_sizes,
                 lr: float, updates_per_batch: int, warmup_updates: int, batch_size: int, grad_penalty: float,
                 seed: int):
        super().__init__(embed=None, target=target, window=2, alpha=alpha, scoring="batch")
        self.expert_obs, self.expert_act = expert_obs.float(), expert_act.float()
        with torch.random.fork_rng():  # D's initial weights from `seed`, the training's stream untouched
            torch.manual_seed(seed)
            self.discriminator = make_gail_discriminator(expert_obs.shape[-1], expert_act.shape[-1], hidden_sizes)
        self.loss = GAILLoss(self.discriminator, use_grad_penalty=grad_penalty > 0, gp_lambda=grad_penalty)
        self.optimizer = torch.optim.Adam(self.loss.parameters(), lr=lr)
        self.updates_per_batch, self.warmup_updates, self.batch_size = updates_per_batch, warmup_updates, batch_size
        self.generator = torch.Generator().manual_seed(seed)
        self.last_loss = float("nan")

    def training_state(self) -> dict:
        """D, its optimiser and its sampling stream: what a resumed fine-tune continues."""
        return {"discriminator": self.discriminator.state_dict(), "optimizer": self.optimizer.state_dict(),
                "generator": self.generator.get_state()}

    def load_training_state(self, state: dict) -> None:
        self.discriminator.load_state_dict(state["discriminator"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.generator.set_state(state["generator"])

    def _expert_sample(self, n: int) -> tuple[torch.Tensor, torch.Tensor]:
        index = torch.randint(len(self.expert_obs), (n,), generator=self.generator)
        return self.expert_obs[index], self.expert_act[index]

    def update(self, obs: torch.Tensor, act: torch.Tensor) -> float:
        """One GAILLoss step: the policy's pairs (obs, act) [N, *] against N expert pairs drawn at random."""
        expert_obs, expert_act = self._expert_sample(len(obs))
        data = TensorDict({"observation": expert_obs, "action": expert_act,
                           "collector_observation": obs, "collector_action": act}, batch_size=[len(obs)])
        with torch.enable_grad():
            loss = self.loss(data)["loss"]  # the BCE of both sides, the gradient penalty included
            self.optimizer.zero_grad()
            loss.backward()
            self.optimizer.step()
        self.last_loss = loss.item()
        return self.last_loss

    @torch.no_grad()
    def probability(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        """D(s, a) [N] of pairs [N, *]."""
        return self.discriminator(TensorDict({"observation": obs, "action": act}, batch_size=[len(obs)]))["d_logits"][..., 0]

    @torch.no_grad()
    def score_batch(self, batch: TensorDictBase) -> TensorDictBase:
        """Train D `updates_per_batch` steps on the batch's pairs, then write α · D(s, a) as each step's style reward."""
        obs, act = batch[self.obs_key].reshape(-1, self.expert_obs.shape[-1]), batch[self.action_key].reshape(-1, self.expert_act.shape[-1])
        for _ in range(self.updates_per_batch):
            self.update(obs, act)
        batch["next"].set("style_reward", (self.alpha * self.probability(obs, act)).reshape(*batch.shape, 1))
        return batch

    @torch.no_grad()
    def relabel_sequence(self, obs, act, done, chunk: int = 4096):
        """The base's replayed transitions: D first learns them apart from the expert's (`warmup_updates` steps
        on minibatches of `batch_size`), then each step is paid α · D(s, a)."""
        obs, act = obs.float(), act.float()
        for _ in range(self.warmup_updates):
            index = torch.randint(len(obs), (self.batch_size,), generator=self.generator)
            self.update(obs[index], act[index])
        return (self.alpha * torch.cat([self.probability(o, a) for o, a in zip(obs.split(chunk), act.split(chunk))])).unsqueeze(-1), None


def check_gail(cfg) -> None:
    """baseline=gail: a SAC fine-tune of the Hopper base whose reward transform is GAIL's alone."""
    if cfg.finetune.algo != "sac" or observes(cfg) or cfg.finetune.probe.credit:
        raise StyleshotError("baseline=gail fine-tunes the base with SAC on GAIL's reward alone: it needs finetune.algo=sac, "
                             "no reward.observe_style or finetune.probe.observe_features or observe_action, and finetune.probe.credit=0.")
    steps = {"baseline.updates_per_batch": cfg.baseline.updates_per_batch, "baseline.batch_size": cfg.baseline.batch_size}
    for name, value in steps.items():
        if value < 1:
            raise StyleshotError(f"{name} must be a whole number, 1 or more, got {value}.")
    if cfg.baseline.warmup_updates < 0 or cfg.baseline.grad_penalty < 0:
        raise StyleshotError(f"baseline.warmup_updates and baseline.grad_penalty must be 0 or more, got "
                             f"{cfg.baseline.warmup_updates} and {cfg.baseline.grad_penalty}.")
    if not cfg.baseline.lr > 0:
        raise StyleshotError(f"baseline.lr must be a number above 0, got {cfg.baseline.lr}.")

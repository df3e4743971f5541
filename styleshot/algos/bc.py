"""Behaviour cloning (the paper's Fig. 4 baseline) with TorchRL's `BCLoss`: one explicit loop.

The cloned policy is the SAC actor (a tanh-squashed Gaussian), trained by maximum likelihood on
(observation, action) pairs: `BCLoss` on a stochastic actor is −log π(a_expert | s), so the policy
learns the data's action distribution (its spread too), which is what graded rollouts sample.
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.objectives import BCLoss

# Expert actions are tanh samples stored as float32: some are exactly ±1, where log π is −inf.
ACTION_MARGIN = 1e-5


def make_bc_loss(actor) -> BCLoss:
    """TorchRL's behaviour-cloning loss on `actor`: the negative log-likelihood of the data's actions."""
    return BCLoss(actor)


def inside_bounds(actions: torch.Tensor, action_spec) -> torch.Tensor:
    """`actions` moved ACTION_MARGIN inside the action bounds (the likelihood is finite there)."""
    low, high = action_spec.space.low, action_spec.space.high
    margin = ACTION_MARGIN * (high - low) / 2
    return torch.maximum(torch.minimum(actions, high - margin), low + margin)


@torch.no_grad()
def action_distance(actor, observations: torch.Tensor, actions: torch.Tensor) -> float:
    """Mean Euclidean distance between the policy's mode at `observations` and the data's `actions`."""
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        mode = actor(TensorDict({"observation": observations}, batch_size=[len(observations)]))["action"]
    return float((mode - actions).norm(dim=-1).mean())


@torch.no_grad()
def action_nll(actor, observations: torch.Tensor, actions: torch.Tensor, action_spec) -> float:
    """`BCLoss` on the pairs without a step: the mean −log π(a | s) of `actions` (held-out pairs: how well it generalises)."""
    data = TensorDict({"observation": observations, "action": inside_bounds(actions, action_spec)},
                      batch_size=[len(observations)])
    return make_bc_loss(actor)(data)["loss_bc"].item()


def train_bc(actor, observations: torch.Tensor, actions: torch.Tensor, action_spec, *, epochs: int, batch_size: int,
             lr: float, min_updates: int, seed: int, tracker=None) -> dict:
    """Fit `actor` to the pairs (`observations`, `actions`) with `BCLoss` and Adam, in place.

    Each epoch is one shuffled pass in minibatches of `batch_size`; with few pairs (one demonstration)
    there are as many epochs as it takes to make `min_updates` gradient steps. Logs `train/bc_loss` per
    epoch (step: the updates so far); returns the first and last epoch's mean loss and the updates made.
    """
    loss_module = make_bc_loss(actor)
    optimizer = torch.optim.Adam(loss_module.parameters(), lr=lr)
    data = TensorDict({"observation": observations, "action": inside_bounds(actions, action_spec)},
                      batch_size=[len(observations)])
    per_epoch = max(1, -(-len(data) // batch_size))
    epochs = max(epochs, -(-min_updates // per_epoch))
    generator = torch.Generator().manual_seed(seed)
    losses, updates = [], 0
    for epoch in range(epochs):
        order = torch.randperm(len(data), generator=generator)
        epoch_losses = []
        for start in range(0, len(data), batch_size):
            loss = loss_module(data[order[start:start + batch_size]])["loss_bc"]
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            epoch_losses.append(loss.item())
            updates += 1
        losses.append(float(np.mean(epoch_losses)))
        if tracker is not None:
            tracker.log_metrics({"train/bc_loss": losses[-1], "train/bc_epoch": float(epoch + 1)}, step=updates)
    return {"loss_first_epoch": losses[0], "loss_last_epoch": losses[-1], "updates": updates, "epochs": epochs}

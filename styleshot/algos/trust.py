"""`finetune.start_kl`: a SAC fine-tune's actor held near the policy it started from.

Measured here (experiments/RESULTS.md, "The fine-tune's dip"; experiments/probes/fine_tune_dip.py): from the Hopper
base, the fine-tune's first SAC actor steps drop the mode return to about a third at any rate from 1e-5 to 1e-4
(3,195 → 1,483 after 100 steps at 1e-4; at 1e-5 → 3,398 after 200, then 1,419 after 400): the critic's action
gradient points the gait past the edge where it falls, which its γ = 0.99 horizon does not see. The anchor is
kickstarting (Schmitt et al. 2018) and the behaviour regularisation that stops a fine-tune from forgetting its
pretrained skill (Wolczyk et al. 2024, "Fine-tuning reinforcement learning models is secretly a forgetting mitigation
problem"): the actor's loss gains

    β · |L_RL| · KL(π_start(· | s) ‖ π(· | s)),

on each minibatch's states, with |L_RL| the RL term's own size (detached; ≈ mean |Q| for SAC's), so β is free of
the return's scale. The KL of the two tanh-squashed Gaussians is that of their Gaussians (the same bijection).
It holds the α = 0 control's return (β 0.1), and holds the anchored method's style back as well: 0 by default.
"""

from __future__ import annotations

import copy

import torch
from tensordict import TensorDictBase

from styleshot.algos.checkpoint import actor_obs_key


class StartTrustRegion:
    """The KL of the current actor to a frozen copy of the starting actor, weighted `weight` (see module), on the
    observation the actor reads (with observe_style, `observation_style`)."""

    def __init__(self, actor, weight: float):
        self.start = copy.deepcopy(actor).requires_grad_(False)
        self.weight, self.obs_key = weight, actor_obs_key(actor)
        self._kl_sum, self._steps = 0.0, 0

    def actor_term(self, loss, sample: TensorDictBase, rl_term: torch.Tensor) -> torch.Tensor:
        """β · |rl_term| · mean KL over `sample`'s states, with `loss`'s current actor."""
        with torch.no_grad():
            start = self.start.get_dist(sample.select(self.obs_key))
        with loss.actor_network_params.to_module(loss.actor_network, preserve_module_state=False):
            now = loss.actor_network.get_dist(sample.select(self.obs_key))
        kl = (now.scale.log() - start.scale.log()
              + (start.scale ** 2 + (start.loc - now.loc) ** 2) / (2 * now.scale ** 2) - 0.5).sum(-1).mean()
        self._kl_sum += kl.item()
        self._steps += 1
        return self.weight * rl_term.detach().abs() * kl

    def state_dict(self) -> dict:
        """The starting actor's weights (a resumed fine-tune stays near the weights it first started from)."""
        return self.start.state_dict()

    def load_state_dict(self, state: dict) -> None:
        self.start.load_state_dict(state)

    def metrics(self) -> dict:
        """`train/start_kl`: the mean KL to the starting actor since the last call, then reset."""
        out = {"train/start_kl": self._kl_sum / self._steps} if self._steps else {}
        self._kl_sum, self._steps = 0.0, 0
        return out

"""`finetune/method=anchored`: the target's own (observation, action) pairs in SAC's actor loss.

The anchors: ROT (Haldar et al. 2022) and DAPG (Rajeswaran et al. 2018) put the demonstration into the actor's
loss; TD3+BC (Fujimoto & Gu 2021) scales the RL term so that the two are comparable. On each SAC step the actor
minimises

    q_scale / mean|Q(s, π(s))| · L_SAC  +  w / (1 + μ) · mean_i[ f_i · (−log π(a_i | s_i)) ],

over a minibatch of the target's pairs (s_i, a_i): L_SAC is SACLoss's own actor loss, f_i = 1 where the critic rates
the target's action at least as high as the policy's, Q(s_i, a_i) ≥ Q(s_i, π(s_i)) (the Q filter of Nair et al. 2018,
which ROT softens to a batch share), and μ ≥ 0 a Lagrange multiplier for the return floor
(`styleshot.reward.constraint.ReturnFloorMultiplier`): each training episode that ends below `task_floor` × the base's
mode return raises it, so the task wins back the loss when the style costs it. The critic, the buffer, the collector
and the temperature stay SACLoss's and TorchRL's.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from styleshot.algos.bc import inside_bounds


class TargetAnchor:
    """The target's pairs, drawn per step with each source's share, and the actor's extra loss term (see module).

    `sources`: (observations [N, D], actions [N, A], share) per source (a demo, an expert's episodes); a pair of a
    source is drawn with probability share / N. `multiplier`: the return floor's λ (None: no floor)."""

    def __init__(self, sources: list[tuple[torch.Tensor, torch.Tensor, float]], action_spec, *, bc_weight: float,
                 q_scale: float, q_filter: bool, batch_size: int, seed: int, multiplier=None):
        self.observations = torch.cat([obs.float() for obs, _, _ in sources])
        self.actions = inside_bounds(torch.cat([act.float() for _, act, _ in sources]), action_spec)
        self.probabilities = torch.cat([torch.full((len(obs),), share / len(obs)) for obs, _, share in sources])
        self.bc_weight, self.q_scale, self.q_filter, self.batch_size = bc_weight, q_scale, q_filter, batch_size
        self.multiplier = multiplier
        self.generator = torch.Generator().manual_seed(seed)
        self._sums: dict[str, float] = {}
        self._steps = 0

    @property
    def weight(self) -> float:
        """The BC term's weight now: bc_weight / (1 + μ)."""
        return self.bc_weight * (self.multiplier.scale if self.multiplier is not None else 1.0)

    def sample(self) -> tuple[torch.Tensor, torch.Tensor]:
        index = torch.multinomial(self.probabilities, self.batch_size, replacement=True, generator=self.generator)
        return self.observations[index], self.actions[index]

    def observe(self, batch: TensorDictBase) -> dict:
        """Each episode that ended in a collected batch moves the floor's multiplier; the anchor's metrics."""
        if self.multiplier is not None:
            self.multiplier.observe_batch(batch)
        out = {"train/anchor_weight": self.weight}
        if self.multiplier is not None:
            out |= {"train/anchor_multiplier": self.multiplier.value, "train/anchor_shortfall": self.multiplier.last_shortfall}
        return out

    def actor_terms(self, loss) -> tuple[torch.Tensor, torch.Tensor]:
        """(the RL term's scale, the weighted BC term) for one SAC step, with `loss`'s current actor and critics."""
        obs, act = self.sample()
        data = TensorDict({"observation": obs}, batch_size=[len(obs)])
        with set_exploration_type(ExplorationType.RANDOM), \
                loss.actor_network_params.to_module(loss.actor_network, preserve_module_state=False):
            dist = loss.actor_network.get_dist(data)
            log_prob = dist.log_prob(act)
            policy_action = dist.sample()
        with torch.no_grad():
            q_target, q_policy = (self._q(loss, obs, a) for a in (act, policy_action))
            keep = (q_target >= q_policy).float() if self.q_filter else torch.ones_like(q_target)
            scale = self.q_scale / q_policy.abs().mean().clamp(min=1e-6)
        bc = -(keep * log_prob).mean()
        self._record({"anchor_nll": -log_prob.mean().item(), "anchor_q_filter_share": keep.mean().item(),
                      "anchor_q_scale": scale.item()})
        return scale, self.weight * bc

    @staticmethod
    def _q(loss, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        """min over SACLoss's critics of Q(obs, act) [N]."""
        td = TensorDict({"observation": obs, "action": act}, batch_size=[len(obs)])
        values = loss._vmap_qnetworkN0(td, loss.qvalue_network_params.detach())
        return values.get(loss.tensor_keys.state_action_value).min(0)[0].squeeze(-1)

    def _record(self, values: dict) -> None:
        for key, value in values.items():
            self._sums[key] = self._sums.get(key, 0.0) + value
        self._steps += 1

    def metrics(self) -> dict:
        """The mean of each step's figures since the last call (`train/anchor_*`), then reset."""
        out = {f"train/{k}": v / self._steps for k, v in self._sums.items()} if self._steps else {}
        self._sums, self._steps = {}, 0
        return out

    def state_dict(self) -> dict:
        return {"generator": self.generator.get_state(),
                "multiplier": None if self.multiplier is None else self.multiplier.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.generator.set_state(state["generator"])
        if state.get("multiplier") is not None and self.multiplier is not None:
            self.multiplier.load_state_dict(state["multiplier"])

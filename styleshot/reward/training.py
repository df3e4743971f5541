"""The fine-tune's side of the style reward: Eq. 3 (`mix_rewards`), the per-batch style metrics and
`StyleTraining`, what a training loop is handed (the env transform, the schedule s_w(c), and the one
`mix` line each loop calls: SAC on every sampled minibatch, PPO on each collected batch before GAE).
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torch import Tensor

from styleshot import StyleshotError
from styleshot.choices import Scoring
from styleshot.reward.transform import OBSERVATION_STYLE, StyleReward


def mix_rewards(env_reward: Tensor, style: Tensor, weight: float, env_weight: float = 1.0) -> Tensor:
    """Eq. 3: R_total = R_env + s_w · R_style (`env_weight` · R_env: 0 trains on the style alone)."""
    return env_weight * env_reward + weight * style


def batch_style_metrics(batch: TensorDictBase, weight: float, target: Tensor, prefix: str = "train",
                        env_weight: float = 1.0, style_scale: float = 1.0) -> dict:
    """Per-step means of one collected batch: env, style and total reward (the style reward times
    `style_scale` in it); cos(ẑ, z) over full windows."""
    nxt = batch["next"]
    env_r, style_r, z = nxt["env_reward"].flatten(), nxt["style_reward"].flatten(), nxt["style_vector"]
    z = z.reshape(-1, z.shape[-1])
    full = z.sum(-1) > 0
    out = {f"{prefix}/env_reward": env_r.mean().item(), f"{prefix}/style_reward": style_r.mean().item(),
           f"{prefix}/style_weight": weight, f"{prefix}/total_reward": mix_rewards(env_r, style_scale * style_r, weight, env_weight).mean().item(),
           f"{prefix}/style_window_fraction": full.float().mean().item()}
    if full.any():
        cos = torch.nn.functional.cosine_similarity(z[full], target.expand_as(z[full]), dim=-1)
        out[f"{prefix}/style_cos"] = cos.mean().item()
    return out


class StyleTraining:
    """What a trainer needs to fine-tune on the style reward: the env transform and the schedule.
    Batch c (1-based) is scored, then mixed by the loop with s_w(c) (`mix`; `env_weight`, from
    reward.env_weight, scales the env reward: 0 fine-tunes on the style reward alone; `normalize`,
    from finetune.probe.normalize, scales the style reward by the env reward's running mean magnitude)."""

    def __init__(self, transform: StyleReward, schedule, env_weight: float = 1.0, normalize: bool = False,
                 selector=None, observer=None, anchor=None):
        self.transform, self.schedule, self.env_weight = transform, schedule, float(env_weight)
        self.anchor = anchor  # finetune/method=anchored: a `styleshot.algos.anchor.TargetAnchor` SAC's actor loss reads
        self.selector = selector  # finetune.probe.keep_best: a `styleshot.grading.TaskFloorSelector` (SAC and PPO keep their best weights)
        self.observer = observer  # the maker of the transform a graded episode's actor reads ẑ from (None: it reads none)
        self.normalize = normalize  # finetune.probe.normalize: the style term in units of the env reward's running scale
        self._env_abs_sum, self._env_frames = 0.0, 0
        self.obs_key = OBSERVATION_STYLE if transform.observe else "observation"  # what actor and critic read
        key = transform.reward_key
        self.reward_key = ("next", *(key if isinstance(key, tuple) else (key,)))  # where PPO writes the mix
        self.agent = transform.agent  # the scored agent of a team, or None

    @property
    def buffer_keys(self) -> list:
        """The `next` entries a SAC buffer keeps beside the two rewards so that `relabel` can pay a minibatch again."""
        return [("next", key) for key in getattr(self.transform, "buffer_keys", ())]

    def relabel(self, sample: TensorDictBase) -> None:
        """A sampled minibatch's style reward paid again by the reward's current state (finetune/method=adversarial's
        D, DAC); the others' stored reward stands."""
        if hasattr(self.transform, "relabel"):
            self.transform.relabel(sample)

    def start_iteration(self, iteration: int, batch: TensorDictBase) -> tuple[float, dict]:
        """Score batch `iteration` (scoring="batch"); its weight s_w(iteration) and style metrics."""
        if self.transform.scoring == Scoring.batch:
            self.transform.score_batch(batch)
        weight = self.schedule(iteration)
        env_reward = batch["next", "env_reward"]
        self._env_abs_sum += env_reward.abs().sum().item()
        self._env_frames += env_reward.numel()
        metrics = batch_style_metrics(batch, weight, self.transform.target, env_weight=self.env_weight,
                                      style_scale=self.style_scale)
        if self.anchor is not None:
            metrics |= self.anchor.observe(batch)
        metrics |= getattr(self.transform, "last", {})  # an online D's last step (finetune/method=adversarial)
        return weight, metrics | {"train/style_scale": self.style_scale}

    def state_dict(self) -> dict:
        """What a resumed fine-tune needs to weigh and score its batches as the killed one did: the running
        env-reward sums, and the state a reward that learns online keeps (GAIL's D)."""
        transform = self.transform.training_state() if hasattr(self.transform, "training_state") else None
        anchor = self.anchor.state_dict() if self.anchor is not None else None
        return {"env_abs_sum": self._env_abs_sum, "env_frames": self._env_frames, "transform": transform, "anchor": anchor}

    def load_state_dict(self, state: dict) -> None:
        self._env_abs_sum, self._env_frames = float(state["env_abs_sum"]), int(state["env_frames"])
        if state.get("transform") is not None:
            self.transform.load_training_state(state["transform"])
        if state.get("anchor") is not None and self.anchor is not None:
            self.anchor.load_state_dict(state["anchor"])

    @property
    def style_scale(self) -> float:
        """What multiplies the style reward in Eq. 3: 1, or (finetune.probe.normalize) the mean |env reward| per
        step over every frame collected so far, so that α is the style term's largest share of the task's."""
        if not self.normalize or self._env_frames == 0:
            return 1.0
        return max(self._env_abs_sum / self._env_frames, 1e-8)

    def mix(self, env_reward: Tensor, style_reward: Tensor, weight: float) -> Tensor:
        """Eq. 3 with this fine-tune's env weight (and, normalised, the style term at the env reward's scale)."""
        return mix_rewards(env_reward, self.style_scale * style_reward, weight, self.env_weight)


def check_env_weight(cfg) -> None:
    """reward.env_weight, the env reward's weight in Eq. 3: 0 or more."""
    if cfg.reward.env_weight < 0:
        raise StyleshotError(f"reward.env_weight must be 0 or more (0: the style reward alone), got {cfg.reward.env_weight}.")

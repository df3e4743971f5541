"""A point on a line whose style is a known function of the policy: the style reward's learnability test.

The steering-reward issue asks first whether SAC can climb the window-level style reward at all,
in an env small enough that nothing else can be the reason. Here the task is to bring a point to
the origin and hold it there (reward 1 - |x| per step); the observation is the position and the
previous action, so a Markov policy can act in any of the scripted styles:

- `steady`: a firm proportional controller with little noise (moderate force, smooth);
- `jittery`: the same controller plus a push that flips sign every step (large action change);
- `gentle`: a weak, capped controller (small force, slow approach).

Each has a distinct window-feature signature (`point_features`), so a discriminator fitted on
scripted windows tells them apart, and a fine-tune's ẑ says how far its policy moved.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torch import Tensor
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs import Compose, EnvBase, RewardSum, StepCounter, TransformedEnv

POINT_STYLES = ("steady", "jittery", "gentle")
STEP_SIZE = 0.05  # x moves by STEP_SIZE * a per step, a in [-1, 1]
POINT_FEATURE_NAMES = ["act_abs_mean", "act_sq_mean", "act_std", "act_change_sq_mean", "act_change_abs_max",
                       "act_sign_flip_rate", "pos_abs_mean", "pos_std"]


class PointEnv(EnvBase):
    """x' = clip(x + STEP_SIZE · a, -2, 2), reward 1 - |x'|; observation [x, previous action]; x0 ~ U(-1, 1)."""

    def __init__(self, seed: int | None = None):
        super().__init__(batch_size=torch.Size([]))
        self.observation_spec = Composite(observation=Unbounded(shape=(2,), dtype=torch.float32))
        self.action_spec = Bounded(low=-1.0, high=1.0, shape=(1,), dtype=torch.float32)
        self.reward_spec = Unbounded(shape=(1,), dtype=torch.float32)
        self.rng = torch.Generator()
        if seed is not None:
            self.set_seed(seed)

    def _reset(self, tensordict: TensorDictBase | None) -> TensorDict:
        x = torch.rand((), generator=self.rng) * 2 - 1
        return TensorDict({"observation": torch.stack([x, torch.zeros(())])}, batch_size=[])

    def _step(self, tensordict: TensorDictBase) -> TensorDict:
        action = tensordict["action"].clamp(-1.0, 1.0)
        x = (tensordict["observation"][0] + STEP_SIZE * action[0]).clamp(-2.0, 2.0)
        return TensorDict({"observation": torch.stack([x, action[0]]),
                           "reward": (1.0 - x.abs()).reshape(1),
                           "done": torch.zeros(1, dtype=torch.bool),
                           "terminated": torch.zeros(1, dtype=torch.bool)}, batch_size=[])

    def _set_seed(self, seed: int | None):
        self.rng.manual_seed(int(seed) if seed is not None else 0)
        return seed


def make_point_env(env_cfg, seed: int, style_reward=None) -> TransformedEnv:
    """The seeded point env with an episode limit (`env.episode_steps`) and returns summed (`style_reward`:
    a `StyleReward` for fine-tuning)."""
    transforms = [StepCounter(max_steps=int(env_cfg.episode_steps))]
    if style_reward is not None:
        transforms.append(style_reward)
    return TransformedEnv(PointEnv(seed), Compose(*transforms, RewardSum()))


def scripted_action(style: str, x: Tensor, t: int, noise: Tensor) -> Tensor:
    """The scripted agent of `style` at position x and step t, with Gaussian `noise`."""
    if style == "steady":
        a = (-2.0 * x).clamp(-0.6, 0.6) + 0.05 * noise
    elif style == "jittery":
        a = (-2.0 * x).clamp(-0.6, 0.6) + 0.6 * (1.0 if t % 2 == 0 else -1.0) + 0.05 * noise
    elif style == "gentle":
        a = (-1.0 * x).clamp(-0.2, 0.2) + 0.03 * noise
    else:
        raise ValueError(f"Unknown point style '{style}': expected one of {', '.join(POINT_STYLES)}.")
    return a.clamp(-1.0, 1.0)


@torch.no_grad()
def scripted_episodes(style: str, env_cfg, episodes: int, seed: int) -> list[tuple[Tensor, Tensor]]:
    """`episodes` rollouts of the scripted `style` agent: (observations [T, 2], actions [T, 1]) each,
    the observation being the one the action was chosen from (as a policy rollout records them)."""
    env = make_point_env(env_cfg, seed)
    gen = torch.Generator().manual_seed(seed)
    out = []
    for _ in range(episodes):
        td = env.reset()
        obs, act = [], []
        for t in range(int(env_cfg.episode_steps)):
            o = td["observation"]
            a = scripted_action(style, o[0], t, torch.randn((), generator=gen)).reshape(1)
            obs.append(o)
            act.append(a)
            td = env.step(td.set("action", a))["next"]
        out.append((torch.stack(obs), torch.stack(act)))
    env.close()
    return out


def point_features(obs: Tensor, act: Tensor) -> Tensor:
    """Window features [N, 8] of obs [N, L, 2] and act [N, L, 1]: action magnitude (mean |a|, mean a²,
    std), action change (mean Δa², max |Δa|, sign-flip rate) and position (mean |x|, std)."""
    if obs.ndim != 3 or act.ndim != 3 or obs.shape[-1] != 2 or act.shape[-1] != 1 or obs.shape[:2] != act.shape[:2]:
        raise ValueError(f"point_features needs observations [N, L, 2] and actions [N, L, 1], "
                         f"got {tuple(obs.shape)} and {tuple(act.shape)}.")
    if obs.shape[1] < 2:
        raise ValueError(f"point_features needs windows of at least 2 steps, got {obs.shape[1]}.")
    a, x = act[..., 0].float(), obs[..., 0].float()
    change = a[:, 1:] - a[:, :-1]
    flips = (torch.sign(a[:, 1:]) * torch.sign(a[:, :-1]) < 0).float().mean(1)
    return torch.stack([a.abs().mean(1), a.square().mean(1), a.std(1), change.square().mean(1),
                        change.abs().amax(1), flips, x.abs().mean(1), x.std(1)], dim=1)

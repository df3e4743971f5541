"""The multi-task style-conditioned policy π(a | s, z) (the paper's Table 2 / Figs. 5–6 baseline): one
SAC policy for every target, built once per pipeline by content key, like the base.

Its actor and critic read [observation, z_target] (`observation_style`); the z columns start at zero
weight, so it begins as the base policy. It trains with the fine-tune's own reward, schedule and replayed
base transitions, on a target drawn per episode (`TargetDraws`): a named target (a single style's
0.95 / 0.05 vector or one of the pairs) with probability `baseline.named_share`, else a Dirichlet(1) draw
over the env's styles. `stage=baseline baseline=multitask style=...` grades it zero-shot: z held at that
target for every graded episode.
"""

from __future__ import annotations

import copy
import itertools
from pathlib import Path

import numpy as np
import torch
from omegaconf import OmegaConf, open_dict
from tensordict import TensorDictBase

from styleshot import StyleshotError, cache
from styleshot.algos.checkpoint import load_checkpoint
from styleshot.algos.common import seed_everything
from styleshot.algos.registry import trainer
from styleshot.config import MultitaskConfig, group_option
from styleshot.envs import make_env
from styleshot.reward import OBSERVATION_STYLE, StyleReward, StyleTraining, episode_starts
from styleshot.schedules import make_schedule
from styleshot.stages import discriminator, pretrain
from styleshot.stages.finetune_setup import base_replay, finetune_cfg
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


def multitask_cfg(cfg):
    """The fine-tune's config (`stages.finetune_setup.finetune_cfg`) at the multi-task policy's budget."""
    ft = finetune_cfg(cfg)
    with open_dict(ft):
        ft.algo.total_frames = cfg.baseline.total_frames
    return ft


def content_key(cfg) -> str:
    """Key of the multi-task policy: the base's and the reward discriminator's keys, the fine-tune's settings
    (reward, schedule, budget, replay) and its own, `pipeline.seed`, code and profile."""
    sub = {"reward": {k: cfg.reward[k] for k in ("alpha", "window", "env_weight")},
           "schedule": OmegaConf.to_container(cfg.schedule, resolve=True),
           "finetune": {k: cfg.finetune[k] for k in ("frames_per_batch", "lr", "learning_starts", "critic_warmup_frames",
                                                     "base_buffer_frames", "schedule_scale")},
           "multitask": {k: cfg.baseline[k] for k in ("total_frames", "named_share")}, "seed": cfg.pipeline.seed}
    upstream = [pretrain.content_key(cfg, cfg.pipeline.seed), discriminator.content_key(cfg, cfg.pipeline.seed)]
    return cache.content_key("multitask", sub, upstream, cfg.env.name, cfg.profile.name)


def train(cfg, run, out_dir: Path) -> dict:
    """Fine-tune the base into the multi-task policy; returns {"policy": policy.pt, "checkpoint": checkpoint.pt}."""
    reward_disc = discriminator.ensure(cfg)
    base_state = load_checkpoint(pretrain.ensure(cfg, "checkpoint.pt"), cfg.algo.name)
    ft = multitask_cfg(cfg)
    transform = ConditionedStyleReward(reward_disc.embed, TargetDraws(cfg.env.styles, cfg.baseline.named_share, cfg.seed),
                                       cfg.reward.window, cfg.reward.alpha)
    style = StyleTraining(transform, make_schedule(cfg.schedule, cfg.finetune.schedule_scale), cfg.reward.env_weight)
    replay = {}
    if cfg.finetune.base_buffer_frames:
        replay["init_buffer"] = base_replay(base_state, cfg.finetune.base_buffer_frames, transform, ft.algo.n_steps,
                                            ft.algo.gamma)
    seed_everything(cfg.seed)
    env = make_env(ft.env, seed=cfg.seed, style_reward=transform)
    uniform = FixedTarget(np.ones(len(cfg.env.styles)))  # the loop's periodic evaluations ask for the even mix
    eval_env = make_env(cfg.env, seed=cfg.seed + 10_000, num_envs=1,
                        style_reward=ConditionedStyleReward(reward_disc.embed, uniform, cfg.reward.window, cfg.reward.alpha))
    try:
        result = trainer("sac")(ft, env, eval_env, run, out_dir, None, init_state=base_state, style=style, **replay)
    finally:
        env.close()
        eval_env.close()
    run.log_artifact(result["checkpoint"])
    run.log_artifact(result["policy"])
    return {"policy": result["policy"], "checkpoint": result["checkpoint"]}


def with_multitask(cfg):
    """`cfg` whose `baseline` holds the multi-task policy's settings: its own under baseline=multitask, else
    conf/baseline/multitask.yaml at the profile's budget (a fine-tune with finetune.init=multitask)."""
    if cfg.get("baseline") is not None and cfg.baseline.name == "multitask":
        return cfg
    out, option = copy.deepcopy(cfg), group_option("baseline", "multitask", MultitaskConfig)
    option.total_frames = cfg.profile.baseline.multitask.total_frames
    with open_dict(out):
        out.baseline = option
    return out


def ensure(cfg, artifact: str = "policy.pt") -> Path:
    """The multi-task policy's `artifact` (policy.pt or checkpoint.pt) with `pipeline.seed`: reused by content
    key, trained if missing."""
    pre = pretrain.prerequisite_cfg(with_multitask(cfg))
    return cache.ensure(pre, "multitask", content_key(pre), artifact,
                        lambda run, out_dir: train(pre, run, out_dir)[artifact.removesuffix(".pt")],
                        describe={"multitask.named_share": pre.baseline.named_share})


def actor_input_width(state: dict) -> int:
    """The number of inputs the first layer of a SAC checkpoint's actor reads."""
    weights = [v for k, v in state["loss"].items() if k.startswith("actor_network_params") and v.ndim == 2]
    return int(weights[0].shape[-1])


def check_input_width(state: dict, base_state: dict, styles) -> None:
    """finetune.init=multitask: the multi-task checkpoint's actor must read [observation, z] of this base's env."""
    width, obs_dim = actor_input_width(state), actor_input_width(base_state)
    if width != obs_dim + len(styles):
        raise StyleshotError(f"finetune.init=multitask starts from a multi-task policy that reads {width} inputs, but this "
                             f"fine-tune's observation and target give {obs_dim + len(styles)} ({obs_dim} + {len(styles)} "
                             "styles): rebuild it for this env (delete its run from the store) or set finetune.init=base.")


def zero_shot_observer(cfg, reward_disc, target):
    """What a graded episode of the multi-task policy needs: the transform that holds z at `target`."""
    return lambda: ConditionedStyleReward(reward_disc.embed, FixedTarget(target), cfg.reward.window, cfg.reward.alpha)

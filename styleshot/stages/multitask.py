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
from pathlib import Path

from omegaconf import OmegaConf, open_dict

from styleshot import StyleshotError
from styleshot.algos.checkpoint import load_checkpoint
from styleshot.algos.common import seed_everything
from styleshot.algos.registry import trainer
from styleshot.config import MultitaskConfig, Stage, group_option, observes
from styleshot.envs import make_env
from styleshot.reward.build import build_style_training
from styleshot.stages import discriminator, pretrain
from styleshot.stages.finetune_setup import base_replay, finetune_cfg
from styleshot.store import cache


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
                                                     "base_buffer_frames", "schedule_scale")}
                        | ({"start_kl": cfg.finetune.start_kl} if cfg.finetune.get("start_kl") else {}),
           "multitask": {k: cfg.baseline[k] for k in ("total_frames", "named_share")}, "seed": cfg.pipeline.seed}
    upstream = [pretrain.content_key(cfg, cfg.pipeline.seed), discriminator.content_key(cfg, cfg.pipeline.seed)]
    return cache.content_key("multitask", sub, upstream, cfg.env.name, cfg.profile.name)


def train(cfg, run, out_dir: Path, resume_state: dict | None = None) -> dict:
    """Fine-tune the base into the multi-task policy, or continue a killed build's `resume_state`;
    returns {"policy": policy.pt, "checkpoint": checkpoint.pt}."""
    reward_disc = discriminator.ensure(cfg)
    base_state = load_checkpoint(pretrain.ensure(cfg, "checkpoint.pt"), cfg.algo.name)
    ft = multitask_cfg(cfg)
    style = build_style_training(cfg, reward_disc, None, conditioned=True)
    replay = {}
    if cfg.finetune.base_buffer_frames and resume_state is None:
        replay["init_buffer"] = base_replay(base_state, cfg.finetune.base_buffer_frames, style.transform, ft.algo.n_steps,
                                            ft.algo.gamma)
    seed_everything(cfg.seed)
    env = make_env(ft.env, seed=cfg.seed, style_reward=style.transform)
    eval_env = make_env(cfg.env, seed=cfg.seed + 10_000, num_envs=1, style_reward=style.observer())
    try:
        with pretrain.one_thread():  # a build: its weights depend on its key alone
            result = trainer("sac")(ft, env, eval_env, run, out_dir, resume_state,
                                    init_state=None if resume_state else base_state, style=style, **replay)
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
                        lambda run, out_dir, resume_state: train(pre, run, out_dir, resume_state)[artifact.removesuffix(".pt")],
                        describe={"multitask.named_share": pre.baseline.named_share}, resumable=True)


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


def init_state(cfg, base_state: dict) -> dict:
    """The state a fine-tune starts from: the base's, or (finetune.init=multitask) the multi-task policy's, its
    actor reading [observation, z] of this base's env (built if missing)."""
    if cfg.finetune.init != "multitask":
        return base_state
    state = load_checkpoint(ensure(cfg, "checkpoint.pt"), "sac")
    check_input_width(state, base_state, cfg.env.styles)
    return state


def multitask_reward_ok(cfg) -> bool:
    """The multi-task policy's setting: SAC on [observation, z] with the paper's reward (nothing else observed)."""
    return cfg.algo.name == "sac" and cfg.finetune.algo == "sac" and not observes(cfg) and not cfg.finetune.probe.credit \
        and cfg.reward.kind == "cos2" and cfg.finetune.probe.score_window in (None, cfg.reward.window)


def check_init(cfg) -> None:
    """finetune.init: the base, or the multi-task policy with z held at the target (the paper's reward, SAC)."""
    if cfg.finetune.init not in ("base", "multitask"):
        raise StyleshotError(f"finetune.init is the policy a fine-tune starts from: base or multitask, got '{cfg.finetune.init}'.")
    if cfg.finetune.init != "multitask":
        return
    if not multitask_reward_ok(cfg):
        raise StyleshotError("finetune.init=multitask starts from a SAC policy that reads [observation, z] and was trained "
                             "on the paper's reward: it needs algo=sac, finetune.algo=sac, reward.kind=cos2, no "
                             "reward.observe_style or finetune.probe.observe_*, finetune.probe.credit=0 and no "
                             "finetune.probe.score_window.")
    if cfg.stage == Stage.baseline and cfg.baseline is not None and cfg.baseline.name == "gail":
        raise StyleshotError("finetune.init=multitask starts the style reward's fine-tune; baseline=gail fine-tunes the "
                             "base on GAIL's reward: set finetune.init=base.")


def check_multitask(cfg) -> None:
    """baseline=multitask: a SAC policy on [observation, z] fine-tuned from the Hopper base on the paper's reward."""
    if not multitask_reward_ok(cfg):
        raise StyleshotError("baseline=multitask trains a SAC policy that reads [observation, z] on the paper's reward: it "
                             "needs algo=sac, finetune.algo=sac, reward.kind=cos2, no reward.observe_style or "
                             "finetune.probe.observe_*, finetune.probe.credit=0 and no finetune.probe.score_window.")
    if cfg.baseline.total_frames < 1:
        raise StyleshotError(f"baseline.total_frames must be a whole number of frames, 1 or more, got {cfg.baseline.total_frames}.")
    if not 0 <= cfg.baseline.named_share <= 1:
        raise StyleshotError(f"baseline.named_share is a share of the episodes, from 0 to 1, got {cfg.baseline.named_share}.")

"""Checks of a composed config that need no training: one sentence per mistake, before any run starts.

A typo in a choice (an unknown option of a group, `stage`, `reward.kind`, `reward.scoring`,
`evaluate.exploration`, `style.kind`) never gets here: Hydra rejects it at compose time against
the schemas of `styleshot.config`.
"""

from __future__ import annotations

import os

from omegaconf import OmegaConf

from styleshot import StyleshotError
from styleshot.choices import StyleKind
from styleshot.config import Stage, learning_rate_keys, observes

OVERCOOKED_STAGES = (Stage.pretrain, Stage.collect, Stage.discriminator, Stage.finetune, Stage.evaluate)


def validate(cfg) -> None:
    """Raise `StyleshotError` for the first mistake in `cfg`."""
    from styleshot.styles import resolve_target

    if (cfg.env.name == "point") != (cfg.stage == Stage.learnability):
        raise StyleshotError("env=point runs stage=learnability only, and stage=learnability runs on env=point "
                             f"(got env={cfg.env.name} stage={cfg.stage}): use experiment=learnability.")
    if cfg.env.name == "point" and cfg.algo.name != "sac":
        raise StyleshotError(f"stage=learnability fine-tunes with algo=sac, not algo={cfg.algo.name}.")
    if cfg.env.name == "overcooked":
        from styleshot.envs.overcooked import check_settings

        check_settings(cfg.env.layout, cfg.env.horizon, cfg.env.observation)
    if cfg.style.kind in (StyleKind.mix, StyleKind.named, StyleKind.vector):
        resolve_target(cfg.style, cfg.env.styles)
    if cfg.style.kind == StyleKind.random and not (cfg.style.index is not None and 0 <= cfg.style.index < cfg.style.count):
        raise StyleshotError(f"style.index must lie in [0, {cfg.style.count}), got {cfg.style.index}.")
    if cfg.env.name == "overcooked":
        if cfg.stage not in OVERCOOKED_STAGES:
            raise StyleshotError(f"env=overcooked has no stage={cfg.stage}: it runs stage="
                                 f"{', '.join(OVERCOOKED_STAGES[:-1])} and {OVERCOOKED_STAGES[-1]}.")
        if cfg.algo.name != "ppo":
            raise StyleshotError(f"env=overcooked trains with algo=ppo (a team of discrete-action agents), not algo={cfg.algo.name}.")
        if observes(cfg.reward):
            raise StyleshotError("reward.observe_style, observe_features and observe_action are for Hopper: an Overcooked "
                                 "policy does not read ẑ.")
    check_learning_rates(cfg)
    check_device(cfg.device)
    batch = cfg.profile.expert_frames_per_batch
    if batch is not None and batch < 1:
        raise StyleshotError(f"profile.expert_frames_per_batch must be a whole number of frames above 0, got {batch}.")
    waits = {"profile.expert_learning_starts": cfg.profile.expert_learning_starts,
             "profile.expert_critic_warmup_frames": cfg.profile.expert_critic_warmup_frames,
             "finetune.learning_starts": cfg.finetune.learning_starts,
             "finetune.critic_warmup_frames": cfg.finetune.critic_warmup_frames}
    if cfg.algo.name == "sac":
        waits |= {"algo.learning_starts": cfg.algo.learning_starts, "algo.critic_warmup_frames": cfg.algo.critic_warmup_frames}
    for name, frames in waits.items():
        if frames < 0:
            raise StyleshotError(f"{name} must be a whole number of frames, 0 or more, got {frames}.")
    check_finetune_algo(cfg)
    check_env_counts(cfg)  # after the fine-tune's algo: its budget is read through it
    episodes = {"profile.eval_episodes": cfg.profile.eval_episodes}
    if cfg.algo.get("eval_episodes") is not None:
        episodes["algo.eval_episodes"] = cfg.algo.eval_episodes
    for name, count in episodes.items():
        if count < 1:
            raise StyleshotError(f"{name} must be a whole number of episodes, 1 or more, got {count}.")
    for name in ("video_steps", "video_every"):
        if cfg.profile[name] < 1:
            raise StyleshotError(f"profile.{name} must be a whole number of steps, 1 or more, got {cfg.profile[name]}.")
    steps = {"finetune.n_steps": cfg.finetune.n_steps, "finetune.base_buffer_n_steps": cfg.finetune.base_buffer_n_steps}
    if cfg.algo.name == "sac":
        steps["algo.n_steps"] = cfg.algo.n_steps
    if cfg.finetune.algo != "sac" and cfg.finetune.n_steps is not None:
        raise StyleshotError(f"finetune.n_steps is SAC's n-step TD target; a finetune.algo={cfg.finetune.algo} "
                             "fine-tune has its own value estimator (GAE).")
    if cfg.finetune.keep_best and cfg.finetune.algo != "sac":
        raise StyleshotError(f"finetune.keep_best selects among SAC's periodic evaluations; a finetune.algo="
                             f"{cfg.finetune.algo} fine-tune keeps its last weights: set finetune.keep_best=false.")
    if not 0 <= cfg.finetune.task_floor <= 1:
        raise StyleshotError(f"finetune.task_floor is a share of the base's return, from 0 to 1, got {cfg.finetune.task_floor}.")
    if cfg.finetune.constraint_lr <= 0 or cfg.finetune.constraint_max <= 0:
        raise StyleshotError("finetune.constraint_lr and finetune.constraint_max must be above 0, got "
                             f"{cfg.finetune.constraint_lr} and {cfg.finetune.constraint_max}.")
    if cfg.finetune.task_constraint and cfg.env.name == "overcooked":
        raise StyleshotError("finetune.task_constraint reads one agent's episode return; env=overcooked scores a team: "
                             "set finetune.task_constraint=false.")
    if cfg.finetune.constraint_episodes < 1:
        raise StyleshotError(f"finetune.constraint_episodes must be a whole number of episodes, 1 or more, "
                             f"got {cfg.finetune.constraint_episodes}.")
    if not 0 <= cfg.finetune.noise_correlation < 1:
        raise StyleshotError(f"finetune.noise_correlation is the exploration noise's correlation from one step to the next, "
                             f"from 0 (white) up to but not including 1, got {cfg.finetune.noise_correlation}.")
    if cfg.finetune.noise_correlation and cfg.finetune.algo != "sac":
        raise StyleshotError(f"finetune.noise_correlation correlates SAC's collection noise; a finetune.algo="
                             f"{cfg.finetune.algo} fine-tune samples its own: set finetune.noise_correlation=0.")
    check_base_buffer(cfg)
    for name, n in steps.items():
        if n is not None and n < 1:
            raise StyleshotError(f"{name} must be a whole number of steps, 1 or more (1: TD(0)), got {n}.")
    own_steps = cfg.finetune.n_steps or (cfg.algo.n_steps if cfg.algo.name == "sac" else 1)
    if (cfg.finetune.base_buffer_n_steps or 1) > 1 and own_steps == 1:
        raise StyleshotError(f"finetune.base_buffer_n_steps={cfg.finetune.base_buffer_n_steps} needs the fine-tune's own "
                             "n-step target (finetune.n_steps > 1); at TD(0) the replay is one-step too: leave it null.")
    if cfg.reward.env_weight < 0:
        raise StyleshotError(f"reward.env_weight must be 0 or more (0: the style reward alone), got {cfg.reward.env_weight}.")
    check_credit(cfg)
    check_init(cfg)
    if cfg.resume and not os.path.isfile(cfg.resume):
        raise StyleshotError(f"Checkpoint '{cfg.resume}' does not exist: expected a checkpoint.pt written by styleshot.")
    if cfg.stage in (Stage.finetune, Stage.evaluate, Stage.learnability, Stage.baseline):
        check_style_reward(cfg)
        check_grader(cfg)
    if cfg.stage == Stage.baseline:
        check_baseline(cfg)
    if cfg.stage == Stage.evaluate:
        if not cfg.evaluate.policy:
            raise StyleshotError("stage=evaluate needs evaluate.policy=PATH, a policy.pt or checkpoint.pt written by styleshot.")
        if not os.path.isfile(cfg.evaluate.policy):
            raise StyleshotError(f"Checkpoint '{cfg.evaluate.policy}' does not exist: expected a .pt file written by styleshot.")


def check_baseline(cfg) -> None:
    """stage=baseline: a baseline chosen, with a budget, and a target it can be built for."""
    if cfg.baseline is None:
        raise StyleshotError("stage=baseline needs the policy to build: baseline=bc (behaviour cloning), "
                             "baseline=gail (adversarial imitation) or baseline=multitask (one policy for every target).")
    if cfg.baseline.name == "multitask":
        check_multitask(cfg)
        return
    from styleshot.stages.baseline import cloned_style

    cloned_style(cfg)  # a style with demonstrations to clone or imitate
    if cfg.baseline.name == "gail":
        check_gail(cfg)
        return
    budget = {"baseline.epochs": cfg.baseline.epochs, "baseline.batch_size": cfg.baseline.batch_size}
    for name, value in budget.items():
        if value < 1:
            raise StyleshotError(f"{name} must be a whole number, 1 or more, got {value}.")
    if cfg.baseline.min_updates < 0:
        raise StyleshotError(f"baseline.min_updates must be a whole number of updates, 0 or more, got {cfg.baseline.min_updates}.")
    if not cfg.baseline.lr > 0:
        raise StyleshotError(f"baseline.lr must be a number above 0, got {cfg.baseline.lr}.")


def multitask_reward_ok(cfg) -> bool:
    """The multi-task policy's setting: SAC on [observation, z] with the paper's reward (nothing else observed)."""
    return cfg.algo.name == "sac" and cfg.finetune.algo == "sac" and not observes(cfg.reward) and not cfg.reward.credit \
        and cfg.reward.kind == "cos2" and cfg.reward.score_window in (None, cfg.reward.window)


def check_init(cfg) -> None:
    """finetune.init: the base, or the multi-task policy with z held at the target (the paper's reward, SAC)."""
    if cfg.finetune.init not in ("base", "multitask"):
        raise StyleshotError(f"finetune.init is the policy a fine-tune starts from: base or multitask, got '{cfg.finetune.init}'.")
    if cfg.finetune.init != "multitask":
        return
    if not multitask_reward_ok(cfg):
        raise StyleshotError("finetune.init=multitask starts from a SAC policy that reads [observation, z] and was trained "
                             "on the paper's reward: it needs algo=sac, finetune.algo=sac, reward.kind=cos2, no "
                             "reward.observe_*, reward.credit=0 and no reward.score_window.")
    if cfg.stage == Stage.baseline and cfg.baseline is not None and cfg.baseline.name == "gail":
        raise StyleshotError("finetune.init=multitask starts the style reward's fine-tune; baseline=gail fine-tunes the "
                             "base on GAIL's reward: set finetune.init=base.")


def check_multitask(cfg) -> None:
    """baseline=multitask: a SAC policy on [observation, z] fine-tuned from the Hopper base on the paper's reward."""
    if not multitask_reward_ok(cfg):
        raise StyleshotError("baseline=multitask trains a SAC policy that reads [observation, z] on the paper's reward: it "
                             "needs algo=sac, finetune.algo=sac, reward.kind=cos2, no reward.observe_*, reward.credit=0 "
                             "and no reward.score_window.")
    if cfg.baseline.total_frames < 1:
        raise StyleshotError(f"baseline.total_frames must be a whole number of frames, 1 or more, got {cfg.baseline.total_frames}.")
    if not 0 <= cfg.baseline.named_share <= 1:
        raise StyleshotError(f"baseline.named_share is a share of the episodes, from 0 to 1, got {cfg.baseline.named_share}.")


def check_gail(cfg) -> None:
    """baseline=gail: a SAC fine-tune of the Hopper base whose reward transform is GAIL's alone."""
    if cfg.finetune.algo != "sac" or observes(cfg.reward) or cfg.reward.credit:
        raise StyleshotError("baseline=gail fine-tunes the base with SAC on GAIL's reward alone: it needs finetune.algo=sac, "
                             "no reward.observe_style, observe_features or observe_action, and reward.credit=0.")
    steps = {"baseline.updates_per_batch": cfg.baseline.updates_per_batch, "baseline.batch_size": cfg.baseline.batch_size}
    for name, value in steps.items():
        if value < 1:
            raise StyleshotError(f"{name} must be a whole number, 1 or more, got {value}.")
    if cfg.baseline.warmup_updates < 0 or cfg.baseline.grad_penalty < 0:
        raise StyleshotError(f"baseline.warmup_updates and baseline.grad_penalty must be 0 or more, got "
                             f"{cfg.baseline.warmup_updates} and {cfg.baseline.grad_penalty}.")
    if not cfg.baseline.lr > 0:
        raise StyleshotError(f"baseline.lr must be a number above 0, got {cfg.baseline.lr}.")


def check_base_buffer(cfg) -> None:
    """finetune.base_buffer_frames: a whole number of frames, for a SAC fine-tune of a SAC base (with
    observe_style, the replayed transitions get the running ẑ that collection would have written)."""
    frames = cfg.finetune.base_buffer_frames
    if frames < 0:
        raise StyleshotError(f"finetune.base_buffer_frames must be a whole number of frames, 0 or more (0: an empty "
                             f"buffer), got {frames}.")
    if frames and (cfg.algo.name != "sac" or cfg.finetune.algo != "sac"):
        raise StyleshotError(f"finetune.base_buffer_frames replays a SAC base's replay buffer; a finetune.algo="
                             f"{cfg.finetune.algo} fine-tune of an algo={cfg.algo.name} base has none: set it to 0.")


def check_env_counts(cfg) -> None:
    """The base's training (env.num_envs) and the fine-tune's (finetune.num_envs) step whole numbers of
    envs (Overcooked: games), and every collector batch takes the same number of steps from each."""
    for count, batch in (("env.num_envs", "algo.frames_per_batch"), ("finetune.num_envs", "finetune.frames_per_batch")):
        n, frames = OmegaConf.select(cfg, count), OmegaConf.select(cfg, batch)
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise StyleshotError(f"{count} must be a whole number of envs above 0, got {n}.")
        if isinstance(frames, int) and frames % n:
            raise StyleshotError(f"{batch} ({frames}) must be a multiple of {count} ({n}): each batch takes "
                                 "the same number of steps from every env.")


def check_device(device: str) -> None:
    """`device` names a torch device this machine has: cpu, or cuda[:N] where CUDA is available."""
    import re

    import torch

    if not re.fullmatch(r"cpu|cuda(:\d+)?", str(device)):
        raise StyleshotError(f"device must be cpu, cuda or cuda:N, got {device!r}.")
    if device.startswith("cuda"):
        if not torch.cuda.is_available():
            raise StyleshotError(f"device={device} but this machine has no CUDA device torch can use: set device=cpu.")
        index = int(device.partition(":")[2] or 0)
        if index >= torch.cuda.device_count():
            raise StyleshotError(f"device={device} but this machine has {torch.cuda.device_count()} CUDA device(s).")


def check_finetune_algo(cfg) -> None:
    """finetune.algo: the base's algorithm, or PPO on the SAC Hopper base."""
    algo = cfg.finetune.algo
    if algo == cfg.algo.name:
        return
    if algo != "ppo" or cfg.algo.name != "sac" or cfg.env.name != "hopper":
        raise StyleshotError(f"finetune.algo must be the base's algorithm (algo={cfg.algo.name}) or, on env=hopper "
                             f"with algo=sac, ppo; got finetune.algo={algo}.")
    if observes(cfg.reward):
        raise StyleshotError("finetune.algo=ppo cannot be combined with reward.observe_style, observe_features or observe_action: "
                             "the PPO fine-tune starts from the base actor's own inputs.")


def check_grader(cfg) -> None:
    """`evaluate.grader`: a discriminator option of another family than the reward's."""
    from styleshot.stages.discriminator import DISCRIMINATOR_CONF

    grader, options = cfg.evaluate.grader, sorted(p.stem for p in DISCRIMINATOR_CONF.glob("*.yaml"))
    if grader is None:
        return
    if grader not in options:
        raise StyleshotError(f"Unknown evaluate.grader '{grader}': expected one of {', '.join(options)}.")
    if grader == cfg.discriminator.name:
        others = ", ".join(o for o in options if o != grader)
        raise StyleshotError(f"evaluate.grader={grader} is the reward's own family: grade with another ({others}).")


def check_style_reward(cfg) -> None:
    """The style reward's settings, its schedule and the target's demonstration file."""
    from styleshot.schedules import make_schedule

    if cfg.reward.window < 2:
        raise StyleshotError(f"reward.window must be at least 2 steps, got {cfg.reward.window}.")
    if cfg.discriminator.window != cfg.reward.window:
        raise StyleshotError(f"discriminator.window ({cfg.discriminator.window}) must equal reward.window "
                             f"({cfg.reward.window}): the discriminator scores windows of the reward's length.")
    short = cfg.reward.score_window
    if short is not None and not 3 <= short <= cfg.reward.window:
        raise StyleshotError(f"reward.score_window must be null or a whole number of steps from 3 to reward.window "
                             f"({cfg.reward.window}), got {short}.")
    if short is not None and short != cfg.reward.window and observes(cfg.reward):
        raise StyleshotError("reward.score_window and reward.observe_style, observe_features or observe_action cannot be combined: "
                             "what the actor observes is of reward.window-step windows.")
    make_schedule(cfg.schedule, cfg.finetune.schedule_scale)
    if cfg.style.kind == StyleKind.demo:
        from styleshot.demo import read_demo

        read_demo(cfg.style.demo, cfg.env, cfg.reward.window)


def check_credit(cfg) -> None:
    """reward.credit: 0 or more; above 0, on batch-scored windows of one Hopper or point agent, without the task constraint."""
    credit = cfg.reward.credit
    if credit < 0:
        raise StyleshotError(f"reward.credit must be 0 or more (0: the paper's reward), got {credit}.")
    if not credit:
        return
    if cfg.env.name == "overcooked" or cfg.reward.scoring != "batch" or observes(cfg.reward):
        raise StyleshotError("reward.credit scores a single agent's windows once per batch: it needs env=hopper (or point), "
                             "reward.scoring=batch and no reward.observe_style, observe_features or observe_action.")
    if cfg.finetune.task_constraint:
        raise StyleshotError("reward.credit and finetune.task_constraint cannot be combined: set one of them.")


def check_learning_rates(cfg) -> None:
    """Every learning rate of `algo.optim` (`lr`, SAC's `actor_lr`, ...), `finetune.lr` and
    `profile.expert_lr`: a number above 0."""
    rates = {f"algo.optim.{k}": cfg.algo.optim[k] for k in learning_rate_keys(cfg.algo.optim)}
    if cfg.finetune.lr is not None:
        rates["finetune.lr"] = cfg.finetune.lr
    if cfg.profile.expert_lr is not None:
        rates["profile.expert_lr"] = cfg.profile.expert_lr
    for name, value in rates.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
            raise StyleshotError(f"{name} must be a number above 0, got {value!r}.")

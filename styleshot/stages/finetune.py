"""Stage `finetune`: one-shot style fine-tuning of the base policy (paper §3.2, Alg. 3, App. E).

The base policy and the reward discriminator come through their content keys (built if missing).
The env gets a `StyleReward` transform toward z_target (a written vector, or the mean ẑ of ONE
demonstration); the chosen algorithm's own loop trains on env_reward + s_w · style_reward, warm-
started from the base checkpoint. The result is graded by the *grader* (a discriminator of
another family than the reward's, fitted on the held-out splits with another seed), with the
reward discriminator's view beside it as `eval/reward_disc/*`, and the base policy is graded the
same way as the Original-RL control (`eval/base/*`). Graded rollouts sample their actions
(`eval/*`), as the experts' dataset was collected, so the graders see the behaviour distribution
they were fitted on; the policy's mode is graded beside them (`eval/deterministic/*`).
With `finetune.keep_best` a SAC fine-tune keeps its best periodic weights (`TaskFloorSelector`: the
reward's discriminator on episodes of their own, under a floor on the base's return), not its last.
With `finetune.base_buffer_frames` its replay buffer starts with the base's last transitions,
relabeled with the style reward (`base_replay`), not empty.
"""

from __future__ import annotations

import contextlib
import copy
import random

import numpy as np
import torch
from omegaconf import open_dict

from styleshot import tracking
from styleshot.config import observes
from styleshot.constraint import ConstrainedStyleTraining, ReturnFloorMultiplier
from styleshot.credit import CreditedStyleReward, style_training
from styleshot.algos.checkpoint import load_checkpoint
from styleshot.algos.common import evaluate_policy, seed_everything
from styleshot.algos.registry import trainer
from styleshot.envs import make_env, max_episode_steps
from styleshot.grading import TaskFloorSelector, grade, load_policy, log_rollout_video, style_observer
from styleshot.reward import StyleReward
from styleshot.schedules import make_schedule
from styleshot.stages import discriminator, multitask, pretrain
from styleshot.stages.finetune_setup import base_replay, finetune_cfg
from styleshot.targets import target_vector

# finetune.keep_best's episodes are seeded seed + this (the final grade's: seed + 10,000), the same for every candidate.
SELECTION_SEED_OFFSET = 20_000
# finetune.task_constraint's reference episodes of the base are seeded seed + this.
CONSTRAINT_SEED_OFFSET = 30_000


@contextlib.contextmanager
def preserved_rng():
    """Python's, numpy's and torch's random streams as they were before the block."""
    state = random.getstate(), np.random.get_state(), torch.get_rng_state()
    try:
        yield
    finally:
        random.setstate(state[0])
        np.random.set_state(state[1])
        torch.set_rng_state(state[2])


def base_mode_return(cfg, base_actor) -> float:
    """finetune.task_constraint's reference: the base's mean mode return on `constraint_episodes`
    episodes of their own (seed + CONSTRAINT_SEED_OFFSET)."""
    env = make_env(cfg.env, seed=cfg.seed + CONSTRAINT_SEED_OFFSET, num_envs=1)
    try:
        return evaluate_policy(base_actor, env, cfg.finetune.constraint_episodes, max_episode_steps(cfg.env))["eval/return"]
    finally:
        env.close()


def scoring_discriminator(cfg, reward_disc):
    """The discriminator the reward scores with, and its window: `reward_disc` on `reward.window` steps,
    or (reward.score_window) one of the same family fitted on windows of `score_window` steps. The
    target and the grade stay on `reward.window`-step windows."""
    score_window = cfg.reward.score_window
    if score_window is None or score_window == cfg.reward.window:
        return reward_disc, cfg.reward.window
    short = copy.deepcopy(cfg)
    with open_dict(short):
        short.discriminator.window = score_window
    return discriminator.ensure(short), score_window


def make_style_reward(cfg, embed, target, window: int) -> StyleReward:
    """The fine-tune's `StyleReward` toward `target` on `window`-step windows (reward.credit: the credited one)."""
    kwargs = dict(alpha=cfg.reward.alpha, kind=cfg.reward.kind, scoring=cfg.reward.scoring, **reward_inputs(cfg.env))
    if cfg.reward.credit:
        return CreditedStyleReward(embed, target, window, credit=cfg.reward.credit, **kwargs)
    return StyleReward(embed, target, window, **kwargs)


def reward_inputs(env_cfg) -> dict:
    """What `StyleReward` scores in this env: Hopper's (observation, action); in Overcooked player 0's
    `info["record"]` written by each step, its action and its entry of the team reward."""
    if env_cfg.name != "overcooked":
        return {}
    return {"agent": 0, "obs_after_step": True, "in_keys": (("player", "info", "record"), ("player", "action")),
            "reward_key": ("player", "reward")}


def first_and_last_fifth(values: list[float]) -> tuple[float, float]:
    """The mean of the first and of the last fifth of a per-iteration series (does the style reward climb?)."""
    n = max(1, len(values) // 5)
    return float(np.mean(values[:n])), float(np.mean(values[-n:]))


def convergence_round(values: list[float], window: int = 10, within: float = 0.05) -> int | None:
    """Table 4's convergence round: the first iteration (1-based) at which the `window`-iteration moving
    average of the composite training reward comes within `within` (relative) of its best value."""
    if len(values) < window:
        return None
    average = np.convolve(np.asarray(values, dtype=float), np.ones(window) / window, mode="valid")
    best = average.max()
    reached = np.nonzero(average >= best - within * abs(best))[0]
    return int(reached[0]) + window


def log_plots(run, final: dict, target: np.ndarray, cfg) -> None:
    """plots/training_rewards.png (Fig. 16, from the run's logged history) and plots/style_vector.png."""
    import tempfile
    from pathlib import Path

    from styleshot.plots import style_vector_png, training_rewards_png

    styles = list(cfg.env.styles)
    name = cfg.style.get("name", cfg.style.kind)
    with tempfile.TemporaryDirectory() as tmp:
        keys = ("train/total_reward", "train/env_reward", "train/style_reward", "train/style_weight")
        history = {k: run.metric_history(k) for k in keys}
        if any(history.values()):
            run.log_artifact(training_rewards_png(history, Path(tmp) / "training_rewards.png", f"style {name}"), "plots")
        vectors = {label: np.array([final[f"{prefix}/style_vector_{s}"] for s in styles])
                   for label, prefix in (("fine-tune", "eval"), ("Original RL", "eval/base"))
                   if f"{prefix}/style_vector_{styles[0]}" in final}
        if vectors:
            vectors["target"] = target / target.sum()
            run.log_artifact(style_vector_png(vectors, styles, Path(tmp) / "style_vector.png",
                                              f"ẑ (evaluation discriminator), style {name}"), "plots")


def run(cfg, make_reward=None, stage: str = "finetune") -> dict:
    """The `stage=finetune` job (the default): fine-tune the base policy toward the style target.
    `make_reward(cfg, target)` replaces the style reward's transform (`baseline=gail`: GAIL's), the run
    logged as `stage`; everything else, the grading included, is the fine-tune's."""
    schedule = make_schedule(cfg.schedule, cfg.finetune.schedule_scale)
    reward_disc = discriminator.ensure(cfg)
    target, target_info = target_vector(cfg, reward_disc)  # a demo's target: ẑ of reward.window-step windows
    scoring_disc, score_window = scoring_discriminator(cfg, reward_disc)
    eval_disc = discriminator.ensure_grader(cfg)
    base_ckpt = pretrain.ensure(cfg, "checkpoint.pt")
    base_state = load_checkpoint(base_ckpt, cfg.algo.name)
    ft = finetune_cfg(cfg)
    resume_state = load_checkpoint(cfg.resume, ft.algo.name) if cfg.resume else None
    with tracking.start_run(cfg, stage, resume_run_id=resume_state.get("run_id") if resume_state else None) as run:
        run.log_metrics({f"target/{s}": float(v) for s, v in zip(cfg.env.styles, target)} | target_info, step=0)
        observer = style_observer(cfg, reward_disc, target, observes(cfg.reward), cfg.reward.observe_features,
                                  cfg.reward.observe_action)
        init_state = base_state
        if cfg.finetune.init == "multitask":  # π(a | s, z) with z held at the target, paid as the fine-tune is
            init_state = load_checkpoint(multitask.ensure(cfg, "checkpoint.pt"), "sac")
            multitask.check_input_width(init_state, base_state, cfg.env.styles)
            observer = multitask.zero_shot_observer(cfg, reward_disc, target)
        # An actor that observes ẑ (and the window's features) needs them at every step, so it scores per step.
        if make_reward is not None:
            transform = make_reward(cfg, target)
        else:
            transform = observer() if observer else make_style_reward(cfg, scoring_disc.embed, target, score_window)
        seed_everything(cfg.seed)  # whatever ran before in this process (prerequisites, a sweep) must not matter
        env = make_env(ft.env, seed=cfg.seed, style_reward=transform)
        eval_env = make_env(cfg.env, seed=cfg.seed + 10_000, num_envs=1, style_reward=observer() if observer else None)
        action_spec = eval_env.action_spec_unbatched
        selector = None
        if cfg.finetune.keep_best:
            with preserved_rng():  # building the base's actor draws initial weights: not from the training's stream
                selector = TaskFloorSelector(cfg, reward_disc, target, cfg.seed + SELECTION_SEED_OFFSET,
                                             load_policy(base_ckpt, cfg, action_spec), cfg.finetune.task_floor, observer)
        if cfg.finetune.task_constraint:
            with preserved_rng():
                reference = base_mode_return(cfg, load_policy(base_ckpt, cfg, action_spec))
            run.log_metrics({"constraint/base_return": reference}, step=0)
            multiplier = ReturnFloorMultiplier(reference, cfg.finetune.task_floor, cfg.finetune.constraint_lr,
                                               cfg.finetune.constraint_max)
            style = ConstrainedStyleTraining(transform, schedule, multiplier, env_weight=cfg.reward.env_weight,
                                             normalize=cfg.reward.normalize, selector=selector)
        else:
            style = style_training(transform)(transform, schedule, cfg.reward.env_weight, cfg.reward.normalize, selector)
        replay = {}
        if cfg.finetune.base_buffer_frames and not resume_state:
            replay_n_steps = cfg.finetune.base_buffer_n_steps or ft.algo.n_steps
            replayed = base_replay(base_state, cfg.finetune.base_buffer_frames, transform, replay_n_steps, ft.algo.gamma)
            run.log_metrics({"base_buffer/frames": float(len(replayed)),
                             "base_buffer/style_reward": replayed["next", "style_reward"].mean().item()}, step=0)
            replay = {"init_buffer": replayed}
        try:
            result = trainer(ft.algo.name)(ft, env, eval_env, run, pretrain.output_dir(), resume_state,
                                            init_state=None if resume_state else init_state, style=style, **replay)
        finally:
            env.close()
            eval_env.close()
        graders = {"": eval_disc, "reward_disc": reward_disc}
        seed = cfg.seed + 10_000
        final = grade(result["actor"], cfg, graders, target, seed, "eval", observer)
        base_actor = load_policy(base_ckpt, cfg, action_spec)
        final |= grade(base_actor, cfg, graders, target, seed, "eval/base")
        log_rollout_video(run, result["actor"], cfg, eval_disc, seed, observer)
        converged = convergence_round([v for _, v in run.metric_history("train/total_reward")])
        if converged is not None:
            final["train/convergence_round"] = float(converged)
        for key in ("train/style_reward", "train/style_score"):  # the reward the loss read; reward.credit: the paper's part
            if values := [v for _, v in run.metric_history(key)]:
                first, last = first_and_last_fifth(values)
                final |= {f"{key}_first_fifth": first, f"{key}_last_fifth": last}
        run.log_metrics(final, step=result["frames"])
        run.log_artifact(result["checkpoint"])
        run.log_artifact(result["policy"])
        log_plots(run, final, target, cfg)
    print(f"{stage}: {result['frames']} frames toward {np.round(target, 3).tolist()}\n"
          + summary_table(final, target, list(cfg.env.styles), cfg.baseline.name if stage == "baseline" else "fine-tune"))
    return {**result, "final": final, "target": target}


def target_styles(target: np.ndarray, styles: list[str]) -> list[str]:
    """The styles a target asks for: those above half its largest entry (a single style, or a pair)."""
    return [s for s, v in zip(styles, target) if v > target.max() * 0.5]


def summary_table(final: dict, target: np.ndarray, styles: list[str], name: str = "fine-tune") -> str:
    """Base and fine-tune side by side under the grader (sampled actions, and the mode), and whether
    the target's styles became the top of the fine-tune's mean ẑ."""
    wanted = target_styles(target, styles)
    acc = "top1_accuracy" if len(wanted) == 1 else "top2_accuracy"
    header = f"{'':24}{'return':>9}" + "".join(f"{s:>9}" for s in styles) + f"{'cos':>8}{acc.replace('_', ' '):>15}"
    lines = [header]
    for label, prefix in (("base (sampled)", "eval/base"), (f"{name} (sampled)", "eval"),
                          ("base (mode)", "eval/base/deterministic"), (f"{name} (mode)", "eval/deterministic")):
        get = lambda key: final.get(f"{prefix}/{key}", float("nan"))  # noqa: E731
        lines.append(f"{label:24}{get('return'):9.1f}" + "".join(f"{get(f'style_vector_{s}'):9.3f}" for s in styles)
                     + f"{get('style_cos'):8.3f}{get(acc):15.2f}")
    lines.append(f"{'target':24}{'':9}" + "".join(f"{v:9.3f}" for v in target / target.sum()))
    verdicts = []
    for label, prefix in ((name, "eval"), ("base", "eval/base")):
        z = [final.get(f"{prefix}/style_vector_{s}", float("nan")) for s in styles]
        top = {styles[i] for i in np.argsort(z)[::-1][:len(wanted)]}
        verdicts.append(f"{label}: {'yes' if top == set(wanted) else 'no'}")
    what = "the top style" if len(wanted) == 1 else f"the top {len(wanted)} styles"
    lines.append(f"Target {' + '.join(wanted)} {'is' if len(wanted) == 1 else 'are'} {what} of the mean ẑ "
                 f"(sampled): {', '.join(verdicts)}.")
    return "\n".join(lines)

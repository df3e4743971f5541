"""`build_style_training`: the one place a stage asks for its style training.

A stage hands over the fitted reward discriminator and the target; it gets back one `StyleTraining`,
which holds everything the training loop and the grading need: the env transform that scores the
windows (`transform`), the schedule s_w(c), Eq. 3's `mix`, the maker of the transform a graded episode
needs (`observer`, None unless the actor reads ẑ) and, with `finetune.probe.keep_best`, the selector of the
fine-tune's periodic weights. Which reward it is follows the config alone:

- the paper's (Alg. 3): α · cos²(ẑ, z) of the last L steps (`reward.kind=distance`: 1 − ‖ẑ − z‖/√d);
- `finetune.probe.credit` > 0: each action's own share of its window's score added (`credit`);
- `reward.observe_style` (and the probes' `finetune.probe.observe_*`): scored at every step, the running ẑ
  (and the window's features, the last action) appended to what the networks read;
- `finetune.init=multitask`: the multi-task policy's, its z held at the target (`conditioned`);
- given expert pairs (`baseline=gail`): GAIL's α · D(s, a) (`adversarial`);
- `conditioned=True` (the multi-task policy's own training): a target drawn per episode;
- `finetune.probe.task_constraint`: the style weight under a Lagrange multiplier for a return floor (`constraint`).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from styleshot import StyleshotError
from styleshot.algos.anchor import TargetAnchor
from styleshot.choices import StyleKind
from styleshot.config import observes
from styleshot.features import ACT_DIM
from styleshot.reward.adversarial import GAILReward
from styleshot.reward.amp import AdversarialStyleReward
from styleshot.reward.conditioned import ConditionedStyleReward, FixedTarget, TargetDraws, zero_shot_observer
from styleshot.reward.constraint import ConstrainedStyleTraining, ReturnFloorMultiplier
from styleshot.reward.credit import CreditedStyleReward, style_training
from styleshot.reward.schedules import make_schedule
from styleshot.reward.training import StyleTraining
from styleshot.reward.transform import StyleReward


class BaseReference(Protocol):
    """What the style training may ask of the base policy (the stage implements it, with rollouts)."""

    def selector(self, observer, floor: float):
        """finetune.probe.keep_best (or a method's keep_best): the selector of the fine-tune's periodic weights under
        `floor` × the base's return."""

    def mode_return(self, episodes: int | None = None) -> float:
        """The base's mean mode return on `episodes` episodes (None: finetune.probe.constraint_episodes), the
        reference of a return floor (finetune.probe.task_constraint, finetune/method=anchored)."""


def reward_inputs(env_cfg) -> dict:
    """What `StyleReward` scores in this env: Hopper's (observation, action); in Overcooked player 0's
    `info["record"]` written by each step, its action and its entry of the team reward."""
    if env_cfg.name != "overcooked":
        return {}
    return {"agent": 0, "obs_after_step": True, "in_keys": (("player", "info", "record"), ("player", "action")),
            "reward_key": ("player", "reward")}


def make_style_reward(cfg, embed, target, window: int) -> StyleReward:
    """The fine-tune's `StyleReward` toward `target` on `window`-step windows (finetune.probe.credit: the credited one)."""
    kwargs = dict(alpha=cfg.reward.alpha, kind=cfg.reward.kind, scoring=cfg.reward.scoring, **reward_inputs(cfg.env))
    if cfg.finetune.probe.credit:
        return CreditedStyleReward(embed, target, window, credit=cfg.finetune.probe.credit, **kwargs)
    return StyleReward(embed, target, window, **kwargs)


def style_observer(cfg, reward_disc, target, enabled: bool, features: bool = False, action: bool = False):
    """If `enabled` (reward.observe_style): a maker of the per-step `StyleReward` whose running ẑ the
    actor reads (one per env, as it keeps windows), followed by the window's standardised features
    if `features` (finetune.probe.observe_features) and the last action if `action` (finetune.probe.observe_action);
    None otherwise."""
    if not enabled:
        return None
    window_stats = standardised_features(cfg, reward_disc) if features else None
    width = reward_disc.standardizer.width if features else 0
    return lambda: StyleReward(reward_disc.embed, target, cfg.reward.window, cfg.reward.alpha, cfg.reward.kind,
                               scoring="step", observe=True, features=window_stats, feature_dim=width,
                               action_dim=ACT_DIM if action else 0)


def standardised_features(cfg, reward_disc):
    """obs [N, L, *], act [N, L, *] -> the windows' features [N, F], standardised as the reward's discriminator reads them."""
    from styleshot.discriminator.model import window_features

    return lambda obs, act: reward_disc.standardizer.transform(window_features(cfg.env.name, obs, act))


def adversarial_reward(cfg, reward_disc, target, target_windows) -> AdversarialStyleReward:
    """finetune/method=adversarial: the online D's transform on the target's windows (features, probabilities)."""
    m = cfg.finetune.method
    return AdversarialStyleReward(reward_disc.embed, target, cfg.reward.window, standardised_features(cfg, reward_disc),
                                  *target_windows, alpha=m.alpha, hidden_sizes=m.hidden_sizes, lr=m.lr,
                                  updates_per_batch=m.updates_per_batch, batch_size=m.batch_size,
                                  grad_penalty=m.grad_penalty, replay_windows=m.replay_windows,
                                  warmup_updates=m.warmup_updates, seed=cfg.seed, **reward_inputs(cfg.env))


def gail_reward(cfg, target, expert_obs, expert_act) -> GAILReward:
    """baseline=gail: GAIL's transform on the expert's (observation, action) pairs, with `cfg.baseline`'s settings."""
    b = cfg.baseline
    return GAILReward(expert_obs, expert_act, target, alpha=cfg.reward.alpha, hidden_sizes=b.hidden_sizes, lr=b.lr,
                      updates_per_batch=b.updates_per_batch, warmup_updates=b.warmup_updates,
                      batch_size=b.batch_size, grad_penalty=b.grad_penalty, seed=cfg.seed)


def conditioned_training(cfg, reward_disc, schedule) -> StyleTraining:
    """The multi-task policy's training: a target drawn per episode (seed `cfg.seed`); its periodic evaluations
    ask for the even mix."""
    transform = ConditionedStyleReward(reward_disc.embed, TargetDraws(cfg.env.styles, cfg.baseline.named_share, cfg.seed),
                                       cfg.reward.window, cfg.reward.alpha)
    uniform = FixedTarget(np.ones(len(cfg.env.styles)))
    observer = lambda: ConditionedStyleReward(reward_disc.embed, uniform, cfg.reward.window, cfg.reward.alpha)  # noqa: E731
    return StyleTraining(transform, schedule, cfg.reward.env_weight, observer=observer)


def build_style_training(cfg, reward_disc, target, *, scoring=None, expert_pairs=None, base: BaseReference | None = None,
                         conditioned: bool = False, target_windows=None) -> StyleTraining:
    """The style training of a fine-tune toward `target` (see the module), scored by `reward_disc`.

    `scoring`: (the discriminator, its window) the reward scores with, when not `reward_disc` on reward.window
    steps (finetune.probe.score_window); `expert_pairs`: (observations, actions) for GAIL's reward; `target_windows`:
    (features, probabilities) of the target's windows for finetune/method=adversarial; `base`: the base policy's
    reference, asked only when the config needs it."""
    schedule = make_schedule(cfg.schedule, cfg.finetune.schedule_scale)
    if conditioned:
        return conditioned_training(cfg, reward_disc, schedule)
    if cfg.finetune.init == "multitask":  # π(a | s, z) with z held at the target
        observer = zero_shot_observer(cfg, reward_disc, target)
    else:
        observer = style_observer(cfg, reward_disc, target, observes(cfg), cfg.finetune.probe.observe_features,
                                  cfg.finetune.probe.observe_action)
    scorer, window = scoring or (reward_disc, cfg.reward.window)
    method = cfg.finetune.method
    if cfg.finetune.probe.keep_best or method.get("keep_best", False):  # the method's floor, else the probe's
        selector = base.selector(observer, method.get("task_floor", cfg.finetune.probe.task_floor))
    else:
        selector = None
    if expert_pairs is not None:
        transform = gail_reward(cfg, target, *expert_pairs)
    elif cfg.finetune.method.name == "adversarial":  # its floor on the style weight, the env reward at its own scale
        m = cfg.finetune.method
        transform = adversarial_reward(cfg, reward_disc, target, target_windows)
        multiplier = ReturnFloorMultiplier(base.mode_return(m.floor_episodes), m.task_floor, m.floor_lr, m.floor_max)
        return ConstrainedStyleTraining(transform, schedule, multiplier, env_weight=cfg.reward.env_weight, normalize=True,
                                        selector=selector)
    else:  # an actor that observes ẑ (and the window's features) needs them at every step, so it scores per step
        transform = observer() if observer else make_style_reward(cfg, scorer.embed, target, window)
    if cfg.finetune.probe.task_constraint:
        multiplier = ReturnFloorMultiplier(base.mode_return(), cfg.finetune.probe.task_floor, cfg.finetune.probe.constraint_lr,
                                           cfg.finetune.probe.constraint_max)
        return ConstrainedStyleTraining(transform, schedule, multiplier, env_weight=cfg.reward.env_weight,
                                        normalize=cfg.finetune.probe.normalize, selector=selector, observer=observer)
    return style_training(transform)(transform, schedule, cfg.reward.env_weight, cfg.finetune.probe.normalize, selector,
                                     observer=observer)


def make_anchor(cfg, sources, action_spec, base: BaseReference) -> TargetAnchor:
    """finetune/method=anchored: the target's pairs `sources` in SAC's actor loss, with `cfg.finetune.method`'s
    settings, the BC weight under a return floor on the base's mode return."""
    m = cfg.finetune.method
    multiplier = ReturnFloorMultiplier(base.mode_return(m.floor_episodes), m.task_floor, m.floor_lr, m.floor_max)
    return TargetAnchor(sources, action_spec, bc_weight=m.bc_weight, q_scale=m.q_scale, q_filter=m.q_filter,
                        batch_size=m.batch_size, seed=cfg.seed, multiplier=multiplier)


def check_method(cfg) -> None:
    """finetune.method: a group option (paper, anchored or adversarial) with its settings in range, and, where it runs
    (stage=finetune; other stages, stage=baseline included, run no method), what our methods need: SAC (adversarial: on
    Hopper, at TD(0)), the base policy's own inputs, their own floor rather than the probe's."""
    method = cfg.finetune.method
    if not hasattr(method, "name"):
        raise StyleshotError(f"finetune.method is a config group: choose it with finetune/method=NAME (paper, anchored or "
                             f"adversarial), its settings with finetune.method.KEY=VALUE; got finetune.method={method}.")
    if method.name == "paper":
        return
    check_method_settings(method)
    if cfg.stage != "finetune":
        return
    if method.name == "anchored" and cfg.finetune.algo != "sac":
        default = " (env=hopper's default)" if cfg.env.name == "hopper" else ""
        raise StyleshotError(f"finetune/method=anchored{default} puts the target's pairs into SAC's actor loss; a "
                             f"finetune.algo={cfg.finetune.algo} fine-tune cannot run it: use finetune/method=paper.")
    if method.name == "adversarial" and (cfg.finetune.algo != "sac" or cfg.env.name != "hopper"):
        raise StyleshotError(f"finetune/method=adversarial pays SAC's sampled minibatches on env=hopper; a finetune.algo="
                             f"{cfg.finetune.algo} fine-tune on env={cfg.env.name} cannot run it yet: use finetune/method=paper.")
    if observes(cfg) or cfg.finetune.init != "base" or cfg.finetune.probe.credit or cfg.finetune.probe.task_constraint:
        raise StyleshotError(f"finetune/method={method.name} fine-tunes the base policy on its own inputs with its own floor: it "
                             "needs finetune.init=base, no reward.observe_style or finetune.probe.observe_features or observe_action, "
                             "and finetune.probe.credit=0, finetune.probe.task_constraint=false (or finetune/method=paper).")
    if method.name == "adversarial" and ((cfg.finetune.probe.n_steps or cfg.algo.n_steps) != 1 or cfg.finetune.probe.score_window):
        raise StyleshotError("finetune/method=adversarial pays each sampled step by its own window's features: it needs the "
                             "one-step TD target (algo.n_steps=1, finetune.probe.n_steps=null) and finetune.probe.score_window=null.")


def check_method_settings(method) -> None:
    """An anchored or adversarial method's settings in range: a floor from 0 to 1, weights and rates above 0, counts."""
    if not 0 <= method.task_floor <= 1:
        raise StyleshotError(f"finetune.method.task_floor is a share of the base's return, from 0 to 1, got {method.task_floor}.")
    positive = ("bc_weight", "q_scale") if method.name == "anchored" else ("alpha", "lr")
    for key in (*positive, "floor_lr", "floor_max"):
        if not method[key] > 0:
            raise StyleshotError(f"finetune.method.{key} must be a number above 0, got {method[key]}.")
    if method.name == "adversarial" and (method.grad_penalty < 0 or method.warmup_updates < 0):
        raise StyleshotError(f"finetune.method.grad_penalty and finetune.method.warmup_updates must be 0 or more, got "
                             f"{method.grad_penalty} and {method.warmup_updates}.")
    counts = ("updates_per_batch", "replay_windows") if method.name == "adversarial" else ()
    for key in ("batch_size", "floor_episodes", *counts):
        if method[key] < 1:
            raise StyleshotError(f"finetune.method.{key} must be a whole number, 1 or more, got {method[key]}.")


def check_style_reward(cfg) -> None:
    """The style reward's settings, its schedule and the target's demonstration file."""
    if cfg.reward.window < 2:
        raise StyleshotError(f"reward.window must be at least 2 steps, got {cfg.reward.window}.")
    if cfg.discriminator.window != cfg.reward.window:
        raise StyleshotError(f"discriminator.window ({cfg.discriminator.window}) must equal reward.window "
                             f"({cfg.reward.window}): the discriminator scores windows of the reward's length.")
    short = cfg.finetune.probe.score_window
    if short is not None and not 3 <= short <= cfg.reward.window:
        raise StyleshotError(f"finetune.probe.score_window must be null or a whole number of steps from 3 to reward.window "
                             f"({cfg.reward.window}), got {short}.")
    if short is not None and short != cfg.reward.window and observes(cfg):
        raise StyleshotError("finetune.probe.score_window and reward.observe_style or finetune.probe.observe_features or observe_action cannot be combined: "
                             "what the actor observes is of reward.window-step windows.")
    make_schedule(cfg.schedule, cfg.finetune.schedule_scale)
    if cfg.style.kind == StyleKind.demo:
        from styleshot.styles import read_demo

        read_demo(cfg.style.demo, cfg.env, cfg.reward.window)

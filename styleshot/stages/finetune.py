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
With `finetune.probe.keep_best` a fine-tune (SAC or PPO) keeps its best periodic weights (`TaskFloorSelector`: the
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
from omegaconf import OmegaConf, open_dict

from styleshot.algos.checkpoint import load_checkpoint, load_train_state
from styleshot.algos.common import evaluate_policy, seed_everything
from styleshot.algos.registry import trainer
from styleshot.console import say
from styleshot.envs import make_env, max_episode_steps
from styleshot.grading import TaskFloorSelector, grade, load_policy, log_rollout_video, statistic_ratios
from styleshot.reward.build import build_style_training, make_anchor, standardised_features
from styleshot.stages import discriminator, multitask, pretrain
from styleshot.stages.finetune_setup import base_replay, finetune_cfg
from styleshot.stages.targets import anchor_sources, target_windows
from styleshot.store import cache, tracking
from styleshot.styles import target_vector

# finetune.probe.keep_best's episodes are seeded seed + this (the final grade's: seed + 10,000), the same for every candidate.
SELECTION_SEED_OFFSET = 20_000
# finetune.probe.task_constraint's reference episodes of the base are seeded seed + this.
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


def base_mode_return(cfg, base_actor, episodes: int | None = None) -> float:
    """A return floor's reference: the base's mean mode return on `episodes` (None: finetune.probe.constraint_episodes)
    episodes of their own (seed + CONSTRAINT_SEED_OFFSET)."""
    env = make_env(cfg.env, seed=cfg.seed + CONSTRAINT_SEED_OFFSET, num_envs=1)
    episodes = episodes or cfg.finetune.probe.constraint_episodes
    try:
        return evaluate_policy(base_actor, env, episodes, max_episode_steps(cfg.env))["eval/return"]
    finally:
        env.close()


def scoring_discriminator(cfg, reward_disc):
    """The discriminator the reward scores with, and its window: `reward_disc` on `reward.window` steps,
    or (finetune.probe.score_window) one of the same family fitted on windows of `score_window` steps. The
    target and the grade stay on `reward.window`-step windows."""
    score_window = cfg.finetune.probe.score_window
    if score_window is None or score_window == cfg.reward.window:
        return reward_disc, cfg.reward.window
    short = copy.deepcopy(cfg)
    with open_dict(short):
        short.discriminator.window = score_window
    return discriminator.ensure(short), score_window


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

    from styleshot.media.plots import style_vector_png, training_rewards_png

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


class BaseReference:
    """What the style training may ask of the base policy (`styleshot.reward.build.BaseReference`), each under
    preserved random streams: the selector of the fine-tune's periodic weights (finetune.probe.keep_best) and the
    base's mode return that the task constraint keeps a floor on (logged as `constraint/base_return`)."""

    def __init__(self, cfg, run, base_ckpt, reward_disc, target):
        self.cfg, self.run, self.ckpt, self.reward_disc, self.target = cfg, run, base_ckpt, reward_disc, target

    def actor(self):
        """The base's actor (building it draws initial weights: called under preserved streams)."""
        env = make_env(self.cfg.env, seed=self.cfg.seed + 10_000, num_envs=1)
        action_spec = env.action_spec_unbatched
        env.close()
        return load_policy(self.ckpt, self.cfg, action_spec)

    def selector(self, observer, floor: float) -> TaskFloorSelector:
        with preserved_rng():
            return TaskFloorSelector(self.cfg, self.reward_disc, self.target, self.cfg.seed + SELECTION_SEED_OFFSET,
                                     self.actor(), floor, observer)

    def mode_return(self, episodes: int | None = None) -> float:
        with preserved_rng():
            reference = base_mode_return(self.cfg, self.actor(), episodes)
        self.run.log_metrics({"constraint/base_return": reference}, step=0)
        return reference


def job_key(cfg) -> str:
    """The key of a fine-tune job (its whole config but where it logs, how many threads and `resume=`, with the
    code it runs): the same command again finds its killed run by it."""
    sub = {k: v for k, v in OmegaConf.to_container(cfg, resolve=True).items() if k not in ("tracking", "threads", "resume")}
    return cache.content_key("finetune", sub, [], cfg.env.name, cfg.profile.name)


def killed_state(cfg, stage: str, key: str) -> dict | None:
    """The training state of this job's run that a kill left unfinished (its builder gone), or None."""
    if not cfg.tracking.enabled:
        return None
    client = tracking.open_client(cfg.tracking)
    previous = cache.resumable_run(client, cfg.tracking, cfg.env.name, key)
    state = cache.resume_state(client, cfg.tracking, previous) if previous is not None else None
    if state is not None:
        say(f"{stage} {key[:8]}: resuming run {previous.info.run_id[:8]} from its checkpoint at {state['frames']} frames")
    return state


def run(cfg, expert_pairs=None, stage: str = "finetune") -> dict:
    """The `stage=finetune` job (the default): fine-tune the base policy toward the style target.
    `expert_pairs` (observations, actions) put GAIL's reward in the style reward's place (`baseline=gail`), the
    run logged as `stage`, by the paper's form (only stage=finetune runs a finetune/method); everything else, the
    grading included, is the fine-tune's."""
    if stage != "finetune":
        cfg = paper_form(cfg)
    ft = finetune_cfg(cfg)
    resume_state = load_train_state(cfg.resume, ft.algo.name, styled=True) if cfg.resume else None  # before any build
    key = job_key(cfg)
    reward_disc = discriminator.ensure(cfg)
    target, target_info = target_vector(cfg, reward_disc)  # a demo's target: ẑ of reward.window-step windows
    scoring = scoring_discriminator(cfg, reward_disc)
    eval_disc = discriminator.ensure_grader(cfg)
    base_ckpt = pretrain.ensure(cfg, "checkpoint.pt")
    base_state = load_checkpoint(base_ckpt, cfg.algo.name)
    if resume_state is None:
        resume_state = killed_state(cfg, stage, key)
    with tracking.start_run(cfg, stage, content_key=key, resumable=True,
                            resume_run_id=resume_state.get("run_id") if resume_state else None) as run:
        run.log_metrics({f"target/{s}": float(v) for s, v in zip(cfg.env.styles, target)} | target_info, step=0)
        init_state = multitask.init_state(cfg, base_state)
        windows = None
        if cfg.finetune.method.name == "adversarial":  # the target's side of the online discriminator
            *windows, windows_info = target_windows(cfg, target, standardised_features(cfg, reward_disc))
            run.log_metrics(windows_info, step=0)
        base_reference = BaseReference(cfg, run, base_ckpt, reward_disc, target)
        style = build_style_training(cfg, reward_disc, target, scoring=scoring, expert_pairs=expert_pairs,
                                     base=base_reference, target_windows=windows)
        observer = style.observer
        seed_everything(cfg.seed)  # whatever ran before in this process (prerequisites, a sweep) must not matter
        env = make_env(ft.env, seed=cfg.seed, style_reward=style.transform)
        eval_env = make_env(cfg.env, seed=cfg.seed + 10_000, num_envs=1, style_reward=observer() if observer else None)
        action_spec = eval_env.action_spec_unbatched
        if cfg.finetune.method.name == "anchored":  # the target's pairs in the actor's loss
            sources, anchor_info = anchor_sources(cfg, target)
            if cfg.style.kind != "demo":  # no demonstration: the experts' pairs stand in, in proportion to the target
                shares = ", ".join(f"{k.removeprefix('anchor/share_')} {v:.2f}" for k, v in anchor_info.items() if "share_" in k)
                say(f"finetune/method=anchored: style={cfg.style.name} has no demonstration; its pairs are the experts' "
                    f"train episodes, drawn {shares}")
            style.anchor = make_anchor(cfg, sources, action_spec, base_reference)
            run.log_metrics(anchor_info, step=0)
        replay = {}
        if cfg.finetune.base_buffer_frames and not resume_state:
            replay_n_steps = cfg.finetune.probe.base_buffer_n_steps or ft.algo.n_steps
            replayed = base_replay(base_state, cfg.finetune.base_buffer_frames, style.transform, replay_n_steps,
                                   ft.algo.gamma)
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
        final |= statistic_ratios(final)
        log_rollout_video(run, result["actor"], cfg, eval_disc, seed, observer)
        converged = convergence_round([v for _, v in run.metric_history("train/total_reward")])
        if converged is not None:
            final["train/convergence_round"] = float(converged)
        for key in ("train/style_reward", "train/style_score"):  # the reward the loss read; finetune.probe.credit: the paper's part
            if values := [v for _, v in run.metric_history(key)]:
                first, last = first_and_last_fifth(values)
                final |= {f"{key}_first_fifth": first, f"{key}_last_fifth": last}
        run.log_metrics(final, step=result["frames"])
        run.log_artifact(result["checkpoint"])
        run.log_artifact(result["policy"])
        log_plots(run, final, target, cfg)
    control = control_metrics(cfg) if stage == "finetune" else None
    kept = {k: v for k, v in result["metrics"].items() if k == "select/kept_frames"}  # keep_best's choice (0: the base's)
    print(f"{stage}: {result['frames']} frames toward {np.round(target, 3).tolist()}\n"
          + summary_table(final | kept, target, list(cfg.env.styles), cfg.baseline.name if stage == "baseline" else "fine-tune",
                          statistics=dict(cfg.env.get("statistics") or {}), control=control))
    return {**result, "final": final, "target": target}


def paper_form(cfg):
    """`cfg` with the paper's method (what `finetune/method=paper` composes): a baseline's job, a control's."""
    from styleshot.config import PaperMethodConfig, group_option

    out = copy.deepcopy(cfg)
    with open_dict(out):
        out.finetune.method = group_option("finetune/method", "paper", PaperMethodConfig)
    return out


def control_cfg(cfg):
    """This fine-tune's α = 0 control: the same job with the paper's method and the style weight at 0 (what
    `finetune/method=paper reward.alpha=0` on the same command line composes)."""
    control = paper_form(cfg)
    control.reward.alpha = 0.0
    return control


def control_metrics(cfg) -> dict | None:
    """The final metrics of this job's α = 0 control (`control_cfg`) where the store holds a finished one, else
    None (this job is a control itself, or none was run)."""
    if not cfg.tracking.enabled or cfg.reward.alpha == 0:
        return None
    control = cache.find_finished(tracking.open_client(cfg.tracking), cfg.tracking, cfg.env.name, job_key(control_cfg(cfg)))
    return dict(control.data.metrics) if control is not None else None


def target_styles(target: np.ndarray, styles: list[str]) -> list[str]:
    """The styles a target asks for: those above half its largest entry (a single style, or a pair)."""
    return [s for s, v in zip(styles, target) if v > target.max() * 0.5]


def summary_table(final: dict, target: np.ndarray, styles: list[str], name: str = "fine-tune",
                  statistics: dict | None = None, control: dict | None = None) -> str:
    """Base and fine-tune side by side under the grader (sampled actions, and the mode), and the verdict in one
    line (`verdict`; `control`: the α = 0 control's final metrics, where the store holds one)."""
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
    lines.append(verdict(final, wanted, styles, statistics or {}, control))
    return "\n".join(lines + statistics_table(final, name))


VIEWS = ("eval", "eval/deterministic")  # sampled actions, the mode


def ratio(value: float | None, base: float | None) -> float:
    """value / base, NaN where either is missing or the base is 0."""
    return value / base if value is not None and base else float("nan")


def on_top(final: dict, prefix: str, wanted: list[str], styles: list[str]) -> bool:
    """Whether `wanted` are the top len(wanted) styles of `prefix`'s mean ẑ."""
    z = [final.get(f"{prefix}/style_vector_{s}", float("nan")) for s in styles]
    return {styles[i] for i in np.argsort(z)[::-1][:len(wanted)]} == set(wanted)


def moved(final: dict, wanted: list[str], styles: list[str], statistics: dict) -> str:
    """The target styles' behaviour statistics over the base's in both views, and whether each moved its
    style's way (`styleshot.envs.hopper.LOWER_IS_MORE`); '' without statistics (Overcooked)."""
    from styleshot.envs.hopper import LOWER_IS_MORE

    parts, ways = [], []
    for style in wanted:
        stat = statistics.get(style)
        ratios = [final.get(f"{view}/stats/{stat}_ratio", float("nan")) for view in VIEWS]
        if stat is None or all(np.isnan(ratios)):
            continue
        parts.append(f"{stat} {ratios[0]:.2f} / {ratios[1]:.2f} ×")
        ways.append([(r < 1.0) if LOWER_IS_MORE[stat] else (r > 1.0) for r in ratios])
    if not parts:
        return ""
    both = ["yes" if all(w[i] for w in ways) else "no" for i in range(2)]
    return f"; {', '.join(parts)} (its way: {both[0]} / {both[1]})"


def verdict(final: dict, wanted: list[str], styles: list[str], statistics: dict, control: dict | None = None) -> str:
    """One line: is the target on top of the mean ẑ in both views, what share of the base's return is kept, how
    the target styles' statistics moved; the same for the α = 0 control where `control` holds its metrics."""
    what = "the top style" if len(wanted) == 1 else f"the top {len(wanted)}"

    def line(metrics: dict) -> str:
        top = " / ".join("yes" if on_top(metrics, view, wanted, styles) else "no" for view in VIEWS)
        kept = [ratio(metrics.get(f"{view}/return"), metrics.get(view.replace("eval", "eval/base", 1) + "/return"))
                for view in VIEWS]
        return f"{what} {top}; return {kept[0]:.2f} / {kept[1]:.2f} × the base's" + moved(metrics, wanted, styles, statistics)

    text = f"Target {' + '.join(wanted)} (sampled / mode): {line(final)}"
    if final.get("select/kept_frames") == 0:
        text += " (the base's own weights, kept: no fine-tuned weights kept the floor and read closer to the target)"
    if control is not None:
        text += f"; α = 0 control: {line(control)}"
    return text + "."


def statistics_table(final: dict, name: str) -> list[str]:
    """The behaviour beside ẑ (Hopper): each statistic of base and fine-tune in both views, and the
    fine-tune's ratio to the base."""
    stats = [k.removeprefix("eval/stats/") for k in final if k.startswith("eval/stats/") and not k.endswith("_ratio")]
    if not stats:
        return []
    lines = [f"{'behaviour':24}" + "".join(f"{s:>14}" for s in stats)]
    for label, prefix in (("base (sampled)", "eval/base"), (f"{name} (sampled)", "eval"), ("  ÷ base", "eval"),
                          ("base (mode)", "eval/base/deterministic"), (f"{name} (mode)", "eval/deterministic"),
                          ("  ÷ base", "eval/deterministic")):
        suffix = "_ratio" if label == "  ÷ base" else ""
        lines.append(f"{label:24}" + "".join(f"{final.get(f'{prefix}/stats/{s}{suffix}', float('nan')):14.3f}" for s in stats))
    return lines

"""Stage `learnability` (env=point): does SAC climb the style reward where nothing else is in the way?

The steering-reward issue's first question. In the point env (`styleshot.envs.point`) a style is a
known function of the policy, so a fine-tune that does not move ẑ there cannot be blamed on the
experts, the dataset or the task:

1. Scripted rollouts of each style, split in half by episode: the reward discriminator
   (`discriminator.name`, the GB by default) is fitted on one half, the grader (another family,
   `evaluate.grader` or the fine-tune stage's choice) on the other.
2. The base: the SAC loop on the task reward alone (`conf/env_algo/point_sac.yaml`, budgets in
   `profile.*.point_sac`).
3. The fine-tune: the same loop warm-started from the base, on env_reward + s_w · style_reward
   toward `style` (`finetune.*`, `reward.*`, `schedule`), exactly as stage=finetune runs it.
4. The control: the same fine-tune with the style reward's weight at 0 (and the env's at 1),
   which shows what more training on the task alone does to ẑ (`control/*`).
5. All three graded by the grader with sampled actions and with the mode (`eval/*`,
   `eval/control/*`, `eval/base/*`); `train/style_reward` per iteration, first fifth against last.
"""

from __future__ import annotations

import numpy as np
import torch
from omegaconf import OmegaConf

from styleshot.algos.checkpoint import load_checkpoint
from styleshot.algos.common import seed_everything
from styleshot.algos.registry import trainer
from styleshot.data import WINDOW_STRIDE
from styleshot.discriminator import make_discriminator
from styleshot.discriminator.model import StyleDiscriminator, window_features
from styleshot.envs import make_env
from styleshot.envs.point import scripted_episodes
from styleshot.features import Standardizer, sliding_windows
from styleshot.grading import grade
from styleshot.reward.build import make_style_reward
from styleshot.reward.credit import style_training
from styleshot.reward.schedules import ConstantSchedule, make_schedule
from styleshot.stages import pretrain
from styleshot.stages.discriminator import GRADER_FAMILY, prediction_report
from styleshot.stages.finetune import finetune_cfg, first_and_last_fifth
from styleshot.store import tracking
from styleshot.styles import target_vector


def scripted_windows(cfg, half: int):
    """Window features [N, F] and labels [N] of one half (0 or 1) of each style's scripted episodes."""
    feats, labels = [], []
    for label, style in enumerate(cfg.env.styles):
        episodes = scripted_episodes(style, cfg.env, cfg.env.scripted_episodes, seed=cfg.pipeline.seed + 100 * label)
        for obs, act in episodes[half::2]:
            window = cfg.discriminator.window
            feats.append(window_features("point", sliding_windows(obs, window, WINDOW_STRIDE),
                                         sliding_windows(act, window, WINDOW_STRIDE)))
            labels += [label] * len(feats[-1])
    return torch.cat(feats), np.asarray(labels)


def fit_discriminator(cfg, name: str, half: int, seed: int) -> tuple[StyleDiscriminator, dict]:
    """The `name` estimator fitted on one half of the scripted windows, and its report on the other half."""
    X, y = scripted_windows(cfg, half)
    X_other, y_other = scripted_windows(cfg, 1 - half)
    standardizer = Standardizer().fit(X)
    params = OmegaConf.to_container(cfg.discriminator.params) if name == cfg.discriminator.name else {}
    estimator = make_discriminator(name, random_state=seed, **params).fit(standardizer.transform(X).numpy(), y)
    held = standardizer.transform(X_other).numpy()
    report = prediction_report(y_other, estimator.predict(held), estimator.predict_proba(held), list(cfg.env.styles))
    return StyleDiscriminator(estimator, standardizer, "point", list(cfg.env.styles), cfg.discriminator.window, name), report


def fine_tune(cfg, run, out_dir, base_checkpoint, reward_disc, target, control: bool = False) -> dict:
    """The SAC fine-tune of the base toward `target`, as stage=finetune runs it; `control`: the same
    loop and budget with the style reward's weight at 0 and the env reward's at 1 (the task alone)."""
    transform = make_style_reward(cfg, reward_disc.embed, target, cfg.reward.window)
    schedule = ConstantSchedule(0.0) if control else make_schedule(cfg.schedule, cfg.finetune.schedule_scale)
    style = style_training(transform)(transform, schedule, 1.0 if control else cfg.reward.env_weight)
    ft = finetune_cfg(cfg)
    out_dir.mkdir(parents=True, exist_ok=True)
    seed_everything(cfg.seed)
    env = make_env(ft.env, seed=cfg.seed, style_reward=transform)
    eval_env = make_env(cfg.env, seed=cfg.seed + 10_000)
    try:
        return trainer("sac")(ft, env, eval_env, run, out_dir, None, init_state=load_checkpoint(base_checkpoint, "sac"),
                              style=style)
    finally:
        env.close()
        eval_env.close()


def run(cfg) -> dict:
    """The `stage=learnability` job: discriminators on scripted styles, the base, the fine-tune and its
    control (the same fine-tune with the style reward off: what more training on the task alone does),
    all graded the same way."""
    seed_everything(cfg.seed)
    reward_disc, reward_report = fit_discriminator(cfg, cfg.discriminator.name, 0, cfg.pipeline.seed)
    grader_name = cfg.evaluate.grader or GRADER_FAMILY[cfg.discriminator.name]
    grader, grader_report = fit_discriminator(cfg, grader_name, 1, cfg.pipeline.seed + 1)
    target, _ = target_vector(cfg, reward_disc)
    graders = {"": grader, "reward_disc": reward_disc}
    out_dir = pretrain.output_dir()
    (out_dir / "base").mkdir(parents=True, exist_ok=True)
    with tracking.start_run(cfg, "learnability") as run:
        run.log_metrics({"reward_disc/heldout_macro_f1": reward_report["macro avg"]["f1-score"],
                         "grader/heldout_macro_f1": grader_report["macro avg"]["f1-score"]}
                        | {f"target/{s}": float(v) for s, v in zip(cfg.env.styles, target)}, step=0)
        base = pretrain.train(cfg, _Prefixed(run, "base/"), out_dir / "base")
        result = fine_tune(cfg, run, out_dir / "finetune", base["checkpoint"], reward_disc, target)
        control = fine_tune(cfg, _Prefixed(run, "control/"), out_dir / "control", base["checkpoint"], reward_disc,
                            target, control=True)
        seed = cfg.seed + 10_000
        final = (grade(result["actor"], cfg, graders, target, seed, "eval")
                 | grade(control["actor"], cfg, graders, target, seed, "eval/control")
                 | grade(base["actor"], cfg, graders, target, seed, "eval/base"))
        first, last = first_and_last_fifth([v for _, v in run.metric_history("train/style_reward")])
        final |= {"train/style_reward_first_fifth": first, "train/style_reward_last_fifth": last,
                  "eval/style_cos_gain": final["eval/style_cos"] - final["eval/control/style_cos"]}
        run.log_metrics(final, step=result["frames"])
    styles = list(cfg.env.styles)
    f1 = lambda report: report["macro avg"]["f1-score"]  # noqa: E731
    print(f"learnability: reward disc {cfg.discriminator.name} (held-out macro-F1 {f1(reward_report):.3f}), grader "
          f"{grader_name} ({f1(grader_report):.3f}); target {np.round(target, 3).tolist()}, alpha {cfg.reward.alpha}, "
          f"kind {cfg.reward.kind}, env weight {cfg.reward.env_weight}; the grader's ẑ, sampled actions then the mode")
    for label, prefix in (("base", "eval/base"), ("control", "eval/control"), ("fine-tune", "eval"),
                          ("base (mode)", "eval/base/deterministic"), ("control (mode)", "eval/control/deterministic"),
                          ("fine-tune (mode)", "eval/deterministic")):
        print(f"  {label:16} return {final[f'{prefix}/return']:7.1f}  ẑ "
              + " ".join(f"{s} {final[f'{prefix}/style_vector_{s}']:.3f}" for s in styles)
              + f"  cos {final[f'{prefix}/style_cos']:.3f}")
    print(f"  train/style_reward per step: first fifth {first:.4f}, last fifth {last:.4f}; "
          f"cos gain over the control {final['eval/style_cos_gain']:+.3f}")
    return {"final": final, "base": base, "finetune": result, "control": control, "target": target,
            "reward_report": reward_report, "grader_report": grader_report}


class _Prefixed:
    """A tracker that logs the base's training under `base/` in the job's own run (one run per job)."""

    def __init__(self, run, prefix: str):
        self.run, self.prefix = run, prefix
        self.run_id = run.run_id

    def log_metrics(self, metrics: dict, step: int) -> None:
        self.run.log_metrics({self.prefix + k: v for k, v in metrics.items()}, step=step)

    def log_artifact(self, path, artifact_path: str | None = None) -> None:
        self.run.log_artifact(path, "base" if artifact_path is None else f"base/{artifact_path}")

    def log_checkpoint(self, path) -> None:  # the learnability job is not resumable
        pass

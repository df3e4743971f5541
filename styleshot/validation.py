"""Checks of a composed config that need no training: one sentence per mistake, before any run starts.

A typo in a choice (an unknown option of a group, `stage`, `reward.kind`, `reward.scoring`,
`evaluate.exploration`, `style.kind`) never gets here: Hydra rejects it at compose time against
the schemas of `styleshot.config`. `validate` checks which env runs which stage and algorithm here;
each setting's own check lives beside the schema or the feature it guards, and `validate` calls them
in turn.
"""

from __future__ import annotations

import os

from styleshot import StyleshotError
from styleshot.config import Stage, observes

OVERCOOKED_STAGES = (Stage.pretrain, Stage.collect, Stage.discriminator, Stage.finetune, Stage.evaluate)


def validate(cfg) -> None:
    """Raise `StyleshotError` for the first mistake in `cfg`."""
    from styleshot import config, styles
    from styleshot.reward import build, constraint, credit, training
    from styleshot.stages import baseline, discriminator, finetune_setup, multitask

    check_env_and_stage(cfg)
    styles.check_target(cfg)
    if cfg.env.name == "overcooked":
        check_overcooked(cfg)
    if cfg.env.name == "hopper":
        from styleshot.envs.hopper import check_judging

        check_judging(cfg.env)
    config.check_learning_rates(cfg)
    config.check_device(cfg.device)
    config.check_process(cfg)
    config.check_budgets(cfg)
    finetune_setup.check_finetune_algo(cfg)
    config.check_frames(cfg, ("finetune.total_frames", "finetune.frames_per_batch"))  # read through the fine-tune's algo
    config.check_env_counts(cfg)  # after the fine-tune's algo: its budget is read through it
    config.check_episodes(cfg)
    constraint.check_constraint(cfg)
    finetune_setup.check_finetune(cfg)
    training.check_env_weight(cfg)
    credit.check_credit(cfg)
    build.check_method(cfg)
    multitask.check_init(cfg)
    if cfg.resume and not os.path.isfile(cfg.resume):
        raise StyleshotError(f"Checkpoint '{cfg.resume}' does not exist: expected a checkpoint.pt written by styleshot.")
    if cfg.stage in (Stage.finetune, Stage.evaluate, Stage.learnability, Stage.baseline):
        build.check_style_reward(cfg)
        discriminator.check_grader(cfg)
    if cfg.stage == Stage.style_check:
        discriminator.check_grader(cfg)
    if cfg.stage == Stage.baseline:
        baseline.check_baseline(cfg)
    if cfg.stage == Stage.evaluate:
        if not cfg.evaluate.policy:
            raise StyleshotError("stage=evaluate needs evaluate.policy=PATH, a policy.pt or checkpoint.pt written by styleshot.")
        if not os.path.isfile(cfg.evaluate.policy):
            raise StyleshotError(f"Checkpoint '{cfg.evaluate.policy}' does not exist: expected a .pt file written by styleshot.")


def check_env_and_stage(cfg) -> None:
    """env=point is the learnability test's alone, with SAC; an Overcooked layout, horizon and observation exist."""
    if (cfg.env.name == "point") != (cfg.stage == Stage.learnability):
        raise StyleshotError("env=point runs stage=learnability only, and stage=learnability runs on env=point "
                             f"(got env={cfg.env.name} stage={cfg.stage}): use experiment=learnability.")
    if cfg.env.name == "point" and cfg.algo.name != "sac":
        raise StyleshotError(f"stage=learnability fine-tunes with algo=sac, not algo={cfg.algo.name}.")
    if cfg.env.name == "overcooked":
        from styleshot.envs.overcooked import check_settings

        check_settings(cfg.env.layout, cfg.env.horizon, cfg.env.observation)


def check_overcooked(cfg) -> None:
    """env=overcooked: its stages, a PPO team, and a policy that reads no ẑ."""
    if cfg.stage not in OVERCOOKED_STAGES:
        raise StyleshotError(f"env=overcooked has no stage={cfg.stage}: it runs stage="
                             f"{', '.join(OVERCOOKED_STAGES[:-1])} and {OVERCOOKED_STAGES[-1]}.")
    if cfg.algo.name != "ppo":
        raise StyleshotError(f"env=overcooked trains with algo=ppo (a team of discrete-action agents), not algo={cfg.algo.name}.")
    if observes(cfg):
        raise StyleshotError("reward.observe_style and finetune.probe.observe_features and observe_action are for Hopper: an Overcooked "
                             "policy does not read ẑ.")

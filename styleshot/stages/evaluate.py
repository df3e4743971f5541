"""Stage `evaluate`: roll any policy checkpoint out and grade it against the style target.

`python -m styleshot.run stage=evaluate evaluate.policy=PATH/policy.pt style=mix_0011` logs the
return and, under the evaluation discriminator (`eval/*`) and the reward discriminator
(`eval/reward_disc/*`), the mean ẑ per style, its cos and MSE to z_target and top-1/top-2 accuracy.
"""

from __future__ import annotations

from styleshot.algos.checkpoint import actor_obs_key
from styleshot.envs import make_env
from styleshot.grading import grade, load_policy, log_rollout_video, observed_parts
from styleshot.reward.build import style_observer
from styleshot.reward.transform import OBSERVATION_STYLE
from styleshot.stages import discriminator
from styleshot.store import tracking
from styleshot.styles import target_vector


def run(cfg) -> dict:
    """The `stage=evaluate` job: grade `evaluate.policy` toward the style target."""
    reward_disc = discriminator.ensure(cfg)
    target, info = target_vector(cfg, reward_disc)
    graders = {"": discriminator.ensure_grader(cfg), "reward_disc": reward_disc}
    seed = cfg.seed + 10_000
    env = make_env(cfg.env, seed=seed, num_envs=1)
    actor = load_policy(cfg.evaluate.policy, cfg, env.action_spec_unbatched)  # a team too
    env.close()
    with tracking.start_run(cfg, "evaluate") as run:
        # An observe_style policy reads the running ẑ of the reward discriminator.
        observes = actor_obs_key(actor) == OBSERVATION_STYLE
        features, action = observed_parts(actor, cfg, reward_disc) if observes else (False, False)
        observer = style_observer(cfg, reward_disc, target, observes, features, action)
        metrics = grade(actor, cfg, graders, target, seed, "eval", observer)
        log_rollout_video(run, actor, cfg, graders[""], seed, observer)
        run.log_metrics(metrics | info | {f"target/{s}": float(v) for s, v in zip(cfg.env.styles, target)}, step=0)
    print("evaluate: " + ", ".join(f"{k} {v:.3f}" for k, v in metrics.items() if k.count("/") == 1))
    return metrics

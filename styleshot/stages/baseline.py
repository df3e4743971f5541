"""Stage `baseline`: the policies a style fine-tune is compared with, graded exactly as a fine-tune is.

`stage=baseline baseline=bc style=smooth` clones the smooth expert's trajectories of the dataset's
train split (the split the reward discriminator was fitted on; the val split's pairs measure the
clone's held-out action distance), with TorchRL's `BCLoss`, starting from the base policy's weights
(`baseline.from_scratch=true`: fresh ones). `style=demo style.demo=PATH` clones that ONE
demonstration: one-shot BC, the rival of the one-shot style reward. The clone is graded like a
fine-tune: the same grader (`eval/*`, sampled actions; `eval/deterministic/*`, the mode), the reward
discriminator's view (`eval/reward_disc/*`) and the base policy as the Original-RL control
(`eval/base/*`), on the same episodes' seed.

`baseline=gail` runs the fine-tune itself (`stages.finetune.run`: SAC from the base, the same budget,
schedule and replayed base transitions) with GAIL's reward α · D(s, a) (`styleshot.reward.adversarial`) in the style
reward's place, D fitted to the same pairs BC clones. `baseline=multitask` grades the multi-task
policy (`stages.multitask`, built once per pipeline) zero-shot, its z held at the target.
"""

from __future__ import annotations

import torch

from styleshot import StyleshotError
from styleshot.algos.bc import action_distance, action_nll, train_bc
from styleshot.algos.checkpoint import atomic_torch_save, policy_state
from styleshot.algos.common import seed_everything
from styleshot.algos.registry import load_actor
from styleshot.algos.sac import make_sac_actor
from styleshot.envs import make_env
from styleshot.grading import grade, load_policy, log_rollout_video, statistic_ratios
from styleshot.reward.adversarial import check_gail
from styleshot.reward.conditioned import zero_shot_observer
from styleshot.stages import discriminator, finetune, multitask, pretrain
from styleshot.stages.finetune import summary_table
from styleshot.stages.multitask import check_multitask
from styleshot.stages.targets import expert_pairs
from styleshot.store import tracking
from styleshot.styles import read_demo, target_vector


def cloned_style(cfg) -> str | None:
    """The expert style whose trajectories the baseline learns from (BC clones, GAIL imitates); None for
    `style=demo` (the demo itself)."""
    if cfg.style.kind == "demo":
        return None
    if cfg.style.kind == "named":
        return cfg.style.name
    if cfg.style.kind == "mix" and cfg.style.name.removeprefix("mix_").count("1") == 1:
        return cfg.env.styles[cfg.style.name.removeprefix("mix_").index("1")]
    raise StyleshotError(f"baseline={cfg.baseline.name} learns from demonstrations, and style={cfg.style.name} has none: use style=demo "
                         f"style.demo=PATH or one of the experts' styles ({', '.join(cfg.env.styles)}).")


def bc_data(cfg) -> tuple[torch.Tensor, torch.Tensor, dict, tuple | None]:
    """The pairs BC fits, what to log about them, and held-out pairs (None for one demo)."""
    style = cloned_style(cfg)
    if style is None:
        obs, act = read_demo(cfg.style.demo, cfg.env, cfg.reward.window)
        return torch.from_numpy(obs), torch.from_numpy(act), {"bc/demonstrations": 1.0}, None
    obs, act = expert_pairs(cfg, style, "train")
    return obs, act, {}, expert_pairs(cfg, style, "val")


def run_bc(cfg, run, base_policy, action_spec) -> tuple:
    """Clone the data of `bc_data` (from the base's weights unless `baseline.from_scratch`); log the fit."""
    obs, act, info, heldout = bc_data(cfg)
    seed_everything(cfg.seed)
    if cfg.baseline.from_scratch:
        actor = make_sac_actor(obs.shape[-1], action_spec, cfg.algo.hidden_sizes)
    else:
        actor = load_actor(base_policy, action_spec, cfg.algo.name)
    before = {"bc/action_distance_before": action_distance(actor, obs, act)}
    if heldout is not None:
        before |= {"bc/val_action_distance_before": action_distance(actor, *heldout),
                   "bc/val_nll_before": action_nll(actor, *heldout, action_spec)}
    fit = train_bc(actor, obs, act, action_spec, epochs=cfg.baseline.epochs, batch_size=cfg.baseline.batch_size,
                   lr=cfg.baseline.lr, min_updates=cfg.baseline.min_updates, seed=cfg.seed, tracker=run)
    metrics = info | before | {"bc/pairs": float(len(obs)), "bc/updates": float(fit["updates"]),
                               "bc/epochs": float(fit["epochs"]), "bc/loss_first_epoch": fit["loss_first_epoch"],
                               "bc/loss_last_epoch": fit["loss_last_epoch"],
                               "bc/action_distance": action_distance(actor, obs, act)}
    if heldout is not None:
        metrics |= {"bc/val_action_distance": action_distance(actor, *heldout), "bc/val_nll": action_nll(actor, *heldout, action_spec)}
    return actor, metrics, obs.shape[-1], act.shape[-1]


def run(cfg) -> dict:
    """The `stage=baseline` job: build `cfg.baseline`'s policy toward the style target and grade it
    (baseline=gail: the fine-tune's own job with GAIL's reward in the style reward's place)."""
    if cfg.baseline.name == "gail":
        return finetune.run(cfg, expert_pairs=bc_data(cfg)[:2], stage="baseline")
    reward_disc = discriminator.ensure(cfg)
    target, target_info = target_vector(cfg, reward_disc)
    graders = {"": discriminator.ensure_grader(cfg), "reward_disc": reward_disc}
    base_policy = pretrain.ensure(cfg, "policy.pt")
    env = make_env(cfg.env, seed=cfg.seed, num_envs=1)
    action_spec = env.action_spec_unbatched
    env.close()
    observer = None
    if cfg.baseline.name == "multitask":  # zero-shot: z held at the target
        policy = multitask.ensure(cfg)
        actor, fit = load_policy(policy, cfg, action_spec), {}
        observer = zero_shot_observer(cfg, reward_disc, target)
    with tracking.start_run(cfg, "baseline") as run:
        run.log_metrics({f"target/{s}": float(v) for s, v in zip(cfg.env.styles, target)} | target_info, step=0)
        if cfg.baseline.name == "bc":
            actor, fit, obs_dim, act_dim = run_bc(cfg, run, base_policy, action_spec)
            policy = atomic_torch_save(policy_state(actor, cfg.algo, obs_dim, act_dim), pretrain.output_dir() / "policy.pt")
        seed = cfg.seed + 10_000  # the fine-tune's graded episodes
        final = fit | grade(actor, cfg, graders, target, seed, "eval", observer)
        final |= grade(load_policy(base_policy, cfg, action_spec), cfg, graders, target, seed, "eval/base")
        final |= statistic_ratios(final)
        log_rollout_video(run, actor, cfg, graders[""], seed, observer)
        run.log_metrics(final, step=int(fit.get("bc/updates", 0)))
        run.log_artifact(policy)
    if fit:
        print(f"baseline {cfg.baseline.name}: {int(fit['bc/pairs'])} pairs, {int(fit['bc/updates'])} updates, "
              f"loss {fit['bc/loss_first_epoch']:.3f} → {fit['bc/loss_last_epoch']:.3f}")
    print(summary_table(final, target, list(cfg.env.styles), cfg.baseline.name))
    return {"actor": actor, "final": final, "target": target, "policy": policy}


def check_baseline(cfg) -> None:
    """stage=baseline: a baseline chosen, with a budget, and a target it can be built for."""
    if cfg.baseline is None:
        raise StyleshotError("stage=baseline needs the policy to build: baseline=bc (behaviour cloning), "
                             "baseline=gail (adversarial imitation) or baseline=multitask (one policy for every target).")
    if cfg.baseline.name == "multitask":
        check_multitask(cfg)
        return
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

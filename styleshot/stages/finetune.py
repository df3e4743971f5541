"""Stage `finetune`: one-shot style fine-tuning of the base policy (paper §3.2, Alg. 3, App. E).

The base policy and the reward discriminator come through their content keys (built if missing).
The env gets a `StyleReward` transform toward z_target (a written vector, or the mean ẑ of ONE
demonstration); the chosen algorithm's own loop trains on env_reward + s_w · style_reward, warm-
started from the base checkpoint. The result is graded by the *evaluation* discriminator (fitted
on the held-out splits with another seed), with the reward discriminator's view beside it as
`eval/reward_disc/*`, and the base policy is graded the same way as the Original-RL control
(`eval/base/*`). Graded rollouts sample their actions (`evaluate.exploration=random`), as the
experts' dataset was collected, so the graders see the behaviour distribution they were fitted on;
`evaluate.exploration=deterministic` grades the policy's mode instead.
"""

from __future__ import annotations

import copy

import numpy as np
import torch
from omegaconf import open_dict

from styleshot import StyleshotError, tracking
from styleshot.algos.common import load_actor, load_checkpoint, seed_everything
from styleshot.data import WINDOW_STRIDE
from styleshot.envs import make_env
from styleshot.features import sliding_windows
from styleshot.reward import KINDS, SCORINGS, StyleReward, StyleTraining
from styleshot.schedules import make_schedule
from styleshot.stages import discriminator, pretrain
from styleshot.styles import resolve_target

CODE_VERSION = "1"


def check(cfg) -> None:
    """Every reward and schedule setting a fine-tune needs, checked before anything is built."""
    if cfg.reward.window < 2:
        raise StyleshotError(f"reward.window must be at least 2 steps, got {cfg.reward.window}.")
    if cfg.reward.kind not in KINDS:
        raise StyleshotError(f"Unknown reward.kind '{cfg.reward.kind}': expected one of {', '.join(KINDS)}.")
    if cfg.reward.scoring not in SCORINGS:
        raise StyleshotError(f"Unknown reward.scoring '{cfg.reward.scoring}': expected one of {', '.join(SCORINGS)}.")
    if cfg.discriminator.window != cfg.reward.window:
        raise StyleshotError(f"discriminator.window ({cfg.discriminator.window}) must equal reward.window "
                             f"({cfg.reward.window}): the discriminator scores windows of the reward's length.")
    make_schedule(cfg.schedule, cfg.finetune.schedule_scale)
    if cfg.style.kind in ("mix", "named", "vector"):
        resolve_target(cfg.style, cfg.env.styles)
    if cfg.style.kind == "demo":
        from styleshot.demo import read_demo

        read_demo(cfg.style.demo, cfg.env, cfg.reward.window)


def finetune_cfg(cfg):
    """`cfg` with the algo budget of `finetune` (no random warm-up) and its optional learning rate; a
    team's fine-tune trains player 0's own weights (`share_params=false`), the partner's stay the base's,
    on the delivery reward alone (the paper's R_env; the shaped rewards only taught the base team)."""
    ft = copy.deepcopy(cfg)
    with open_dict(ft):
        if cfg.env.name == "overcooked":  # the task reward is the team's deliveries: no shaping to anneal
            ft.algo.share_params = False
            ft.algo.shaping_anneal_frames = None
            ft.env.shaping_factor = 0.0
        ft.algo.total_frames = cfg.finetune.total_frames
        ft.algo.frames_per_batch = cfg.finetune.frames_per_batch
        if "init_random_frames" in ft.algo:
            ft.algo.init_random_frames = 0
        if cfg.finetune.lr is not None:
            ft.algo.optim.lr = cfg.finetune.lr
    return ft


def target_vector(cfg, model) -> tuple[np.ndarray, dict]:
    """z_target (unit L2 norm) and what to log about it; a demo's is inferred by `model`."""
    if cfg.style.kind == "demo":
        from styleshot.demo import infer_target

        return infer_target(cfg.style.demo, model, cfg.env)
    if cfg.style.kind == "random":
        rng = np.random.default_rng(cfg.pipeline.seed)
        vectors = rng.random((cfg.style.count, len(cfg.env.styles)))
        if not 0 <= cfg.style.index < cfg.style.count:
            raise StyleshotError(f"style.index must lie in [0, {cfg.style.count}), got {cfg.style.index}.")
        v = vectors[cfg.style.index]
        return v / np.linalg.norm(v), {}
    return resolve_target(cfg.style, cfg.env.styles), {}


def reward_inputs(env_cfg) -> dict:
    """What `StyleReward` scores in this env: Hopper's (observation, action); in Overcooked player 0's
    `info["record"]` written by each step, its action and its entry of the team reward."""
    if env_cfg.name != "overcooked":
        return {}
    return {"agent": 0, "obs_after_step": True, "in_keys": (("player", "info", "record"), ("player", "action")),
            "reward_key": ("player", "reward")}


def episode_pairs(td, env_cfg):
    """One rollout's (observations [T, D], actions [T, A]) as the discriminator reads them, and its return."""
    if env_cfg.name == "overcooked":  # player 0; the return is the team's delivery reward
        obs, act = td["next", "player", "info", "record"][:, 0], td["player", "action"][:, 0, None].float()
        return obs, act, td["next", "player", "reward"][:, 0].sum().item()
    return td["observation"], td["action"], td["next", "reward"].sum().item()


@torch.no_grad()
def rollout_windows(actor, env_cfg, episodes: int, seed: int, window: int, exploration: str = "random",
                    style_reward=None):
    """Episodes of `actor` (its mode, or sampled actions with exploration="random"): returns, and
    their `window`-step windows (stride 10). `style_reward`: the `StyleReward` an observe_style
    actor reads its running ẑ from."""
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from styleshot.envs.hopper import max_episode_steps

    if exploration not in ("deterministic", "random"):
        raise StyleshotError(f"evaluate.exploration must be deterministic or random, got '{exploration}'.")
    seed_everything(seed)
    env = make_env(env_cfg, seed=seed, num_envs=1, style_reward=style_reward)
    if env_cfg.name == "overcooked":
        from styleshot.envs.overcooked import set_shaping_factor

        set_shaping_factor(env, 0.0)  # graded on deliveries
    returns, obs, act = [], [], []
    with set_exploration_type(ExplorationType.DETERMINISTIC if exploration == "deterministic" else ExplorationType.RANDOM):
        for _ in range(episodes):
            td = env.rollout(max_episode_steps(env_cfg), actor, break_when_any_done=True)
            episode_obs, episode_act, episode_return = episode_pairs(td, env_cfg)
            returns.append(episode_return)
            if td.shape[0] >= window:
                obs.append(sliding_windows(episode_obs, window, WINDOW_STRIDE))
                act.append(sliding_windows(episode_act, window, WINDOW_STRIDE))
    env.close()
    if not obs:
        return returns, None, None
    return returns, torch.cat(obs), torch.cat(act)


def style_metrics(z: torch.Tensor, target: np.ndarray, styles: list[str], prefix: str) -> dict:
    """cos and MSE of the mean ẑ to z_target, per-window cos, top-1/top-2 accuracy, ẑ per style."""
    target_t = torch.as_tensor(target, dtype=torch.float32)
    mean = z.mean(dim=0)
    out = {f"{prefix}/style_cos": torch.nn.functional.cosine_similarity(mean, target_t, dim=0).item(),
           # ẑ lies on the simplex, so the MSE compares it with the target scaled onto the simplex.
           f"{prefix}/style_mse": (mean - target_t / target_t.sum()).square().mean().item(),
           f"{prefix}/style_window_cos": torch.nn.functional.cosine_similarity(
               z, target_t.expand_as(z), dim=-1).mean().item()}
    out |= {f"{prefix}/style_vector_{s}": mean[k].item() for k, s in enumerate(styles)}
    on = torch.as_tensor(target > target.max() * 0.5)
    if on.sum() == 1:
        out[f"{prefix}/top1_accuracy"] = (z.argmax(-1) == on.int().argmax()).float().mean().item()
    elif on.sum() == 2:
        top2 = torch.zeros_like(z, dtype=torch.bool).scatter_(1, z.topk(2, dim=-1).indices, True)
        out[f"{prefix}/top2_accuracy"] = (top2 == on).all(-1).float().mean().item()
    return out


def grade(actor, cfg, graders: dict, target, seed: int, prefix: str, observer=None) -> dict:
    """Return and style metrics of `actor` under each grader ({"": eval disc, "reward_disc": ...});
    `observer()` makes the transform an observe_style actor needs."""
    returns, obs, act = rollout_windows(actor, cfg.env, cfg.profile.eval_episodes, seed, cfg.reward.window,
                                        cfg.evaluate.exploration, observer() if observer else None)
    out = {f"{prefix}/return": float(np.mean(returns)), f"{prefix}/return_std": float(np.std(returns))}
    if cfg.env.name == "overcooked":  # Table 4's success: a graded game in which the team delivered a soup
        out[f"{prefix}/success_rate"] = float(np.mean([r > 0 for r in returns]))
    if obs is None:
        return out
    for name, model in graders.items():
        out |= style_metrics(model.embed(obs, act), target, list(cfg.env.styles), f"{prefix}/{name}".rstrip("/"))
    return out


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


def load_base_actor(base_ckpt, cfg, action_spec):
    """A saved policy to grade (the base as Original RL; an Overcooked team: both chefs as saved)."""
    if cfg.env.name == "overcooked":
        from styleshot.algos.ppo import load_team_actor

        env = make_env(cfg.env, seed=cfg.seed, num_envs=1)
        actor = load_team_actor(base_ckpt, env)
        env.close()
        return actor
    return load_actor(base_ckpt, action_spec, cfg.algo.name)


def style_observer(cfg, reward_disc, target, enabled: bool):
    """If `enabled` (reward.observe_style): a maker of the per-step `StyleReward` whose running ẑ the
    actor reads (one per env, as it keeps windows); None otherwise."""
    if not enabled:
        return None
    return lambda: StyleReward(reward_disc.embed, target, cfg.reward.window, cfg.reward.alpha, cfg.reward.kind,
                               scoring="step", observe=True)


def run(cfg) -> dict:
    """The `stage=finetune` job (the default): fine-tune the base policy toward the style target."""
    check(cfg)
    schedule = make_schedule(cfg.schedule, cfg.finetune.schedule_scale)
    reward_disc = discriminator.ensure(cfg)
    target, target_info = target_vector(cfg, reward_disc)
    eval_disc = discriminator.ensure(cfg, fit_on="heldout")
    base_ckpt = pretrain.ensure(cfg, "checkpoint.pt")
    base_state = load_checkpoint(base_ckpt, cfg.algo.name)
    resume_state = load_checkpoint(cfg.resume, cfg.algo.name) if cfg.resume else None
    ft = finetune_cfg(cfg)
    with tracking.start_run(cfg, "finetune", resume_run_id=resume_state.get("run_id") if resume_state else None) as run:
        run.log_metrics({f"target/{s}": float(v) for s, v in zip(cfg.env.styles, target)} | target_info, step=0)
        observer = style_observer(cfg, reward_disc, target, cfg.reward.observe_style)
        # An actor that observes ẑ needs it at every step, so observe_style scores per step.
        transform = observer() if observer else StyleReward(reward_disc.embed, target, cfg.reward.window,
                                                            cfg.reward.alpha, cfg.reward.kind, scoring=cfg.reward.scoring,
                                                            **reward_inputs(cfg.env))
        seed_everything(cfg.seed)  # whatever ran before in this process (prerequisites, a sweep) must not matter
        env = make_env(ft.env, seed=cfg.seed, style_reward=transform)
        eval_env = make_env(cfg.env, seed=cfg.seed + 10_000, num_envs=1, style_reward=observer() if observer else None)
        action_spec = eval_env.action_spec_unbatched
        style = StyleTraining(transform, schedule, on_policy=cfg.algo.name == "ppo")
        try:
            result = pretrain.trainer(cfg.algo.name)(ft, env, eval_env, run, pretrain.output_dir(), resume_state,
                                                     init_state=None if resume_state else base_state, style=style)
        finally:
            env.close()
            eval_env.close()
        graders = {"": eval_disc, "reward_disc": reward_disc}
        seed = cfg.seed + 10_000
        final = grade(result["actor"], cfg, graders, target, seed, "eval", observer)
        base_actor = load_base_actor(base_ckpt, cfg, action_spec)
        final |= grade(base_actor, cfg, graders, target, seed, "eval/base")
        converged = convergence_round([v for _, v in run.metric_history("train/total_reward")])
        if converged is not None:
            final["train/convergence_round"] = float(converged)
        run.log_metrics(final, step=result["frames"])
        run.log_artifact(result["checkpoint"])
        run.log_artifact(result["policy"])
        log_plots(run, final, target, cfg)
    print(f"finetune: {result['frames']} frames toward {np.round(target, 3).tolist()}: eval/return "
          f"{final['eval/return']:.1f} (base {final['eval/base/return']:.1f}), eval/style_cos "
          f"{final.get('eval/style_cos', float('nan')):.3f} (base {final.get('eval/base/style_cos', float('nan')):.3f})")
    return {**result, "final": final, "target": target}

"""Grading: roll a policy out and score its style with fitted discriminators (paper §4.1 metrics).

Used by the fine-tune (the result, and the base policy as the Original-RL control) and by
`stage=evaluate` (any saved policy). Graded rollouts sample their actions by default
(`evaluate.exploration=random`), as the experts' dataset was collected.
"""

from __future__ import annotations

import math
import random

import numpy as np
import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

from styleshot import StyleshotError
from styleshot.algos.checkpoint import actor_obs_key
from styleshot.algos.common import regime_policy, seed_everything, view_sampler
from styleshot.algos.registry import load_actor
from styleshot.choices import Exploration
from styleshot.data import WINDOW_STRIDE
from styleshot.envs import make_env, max_episode_steps
from styleshot.envs.hopper import EpisodeBatch, behaviour_statistics
from styleshot.features import ACT_DIM, OBS_DIM, sliding_windows


def episode_pairs(td, env_cfg):
    """One rollout's (observations [T, D], actions [T, A]) as the discriminator reads them, and its return."""
    if env_cfg.name == "overcooked":  # player 0; the return is the team's delivery reward
        obs, act = td["next", "player", "info", "record"][:, 0], td["player", "action"][:, 0, None].float()
        return obs, act, td["next", "player", "reward"][:, 0].sum().item()
    return td["observation"], td["action"], td["next", "reward"].sum().item()


@torch.no_grad()
def rollout_windows(actor, env_cfg, episodes: int, seed: int, window: int, exploration: str = "random",
                    style_reward=None):
    """Episodes of `actor` (its mode, or sampled actions with exploration="random"): returns, their
    `window`-step windows (stride 10) and, on Hopper, their behaviour statistics (means over the
    episodes, `styleshot.envs.hopper.behaviour_statistics`). `style_reward`: the `StyleReward` an
    observe_style actor reads its running ẑ from (without one, Hopper's episodes play side by side:
    `batched_windows`). The sampled view acts in the env's action regime."""
    seed_everything(seed)
    if env_cfg.name == "hopper" and style_reward is None and actor_obs_key(actor) == "observation":
        return batched_windows(actor, env_cfg, episodes, seed, window, exploration)
    env = make_env(env_cfg, seed=seed, num_envs=1, style_reward=style_reward)
    if env_cfg.name == "overcooked":
        from styleshot.envs.overcooked import set_shaping_factor

        set_shaping_factor(env, 0.0)  # graded on deliveries
    returns, obs, act, stats = [], [], [], []
    policy = regime_policy(actor, env_cfg, exploration)  # the sampled view acts in the env's action regime
    with set_exploration_type(ExplorationType.DETERMINISTIC if exploration == Exploration.deterministic else ExplorationType.RANDOM):
        for _ in range(episodes):
            td = env.rollout(max_episode_steps(env_cfg), policy, break_when_any_done=True)
            episode_obs, episode_act, episode_return = episode_pairs(td, env_cfg)
            returns.append(episode_return)
            if env_cfg.name == "hopper":
                stats.append(behaviour_statistics(td["action"], td["next", "observation"][..., :OBS_DIM]))
            if td.shape[0] >= window:
                obs.append(sliding_windows(episode_obs, window, WINDOW_STRIDE))
                act.append(sliding_windows(episode_act, window, WINDOW_STRIDE))
    env.close()
    statistics = {k: float(np.mean([e[k] for e in stats])) for k in stats[0]} if stats else {}
    if not obs:
        return returns, None, None, statistics
    return returns, torch.cat(obs), torch.cat(act), statistics


def batched_windows(actor, env_cfg, episodes: int, seed: int, window: int, exploration: str):
    """`rollout_windows` on Hopper for an actor of the plain observation: the episodes side by side
    (`envs.hopper.EpisodeBatch`, episode i from env seed `seed + i`)."""
    batch = EpisodeBatch(env_cfg, seed=seed, n=episodes)
    played = batch.play(view_sampler(actor, env_cfg, exploration), max_episode_steps(env_cfg), record=True)
    batch.close()
    full = [e for e in played if e["length"] >= window]
    stats = [behaviour_statistics(e["action"], e["next_observation"]) for e in played]
    statistics = {k: float(np.mean([s[k] for s in stats])) for k in stats[0]}
    returns = [e["return"] for e in played]
    if not full:
        return returns, None, None, statistics
    return (returns, torch.cat([sliding_windows(e["observation"], window, WINDOW_STRIDE) for e in full]),
            torch.cat([sliding_windows(e["action"], window, WINDOW_STRIDE) for e in full]), statistics)


@torch.no_grad()
def one_episode(actor, env_cfg, seed: int, exploration: str = "random", style_reward=None):
    """One episode of `actor`: its (observations [T, D], actions [T, A]) as the discriminator reads them."""
    seed_everything(seed)
    env = make_env(env_cfg, seed=seed, num_envs=1, style_reward=style_reward)
    mode = ExplorationType.DETERMINISTIC if exploration == Exploration.deterministic else ExplorationType.RANDOM
    with set_exploration_type(mode):
        td = env.rollout(max_episode_steps(env_cfg), regime_policy(actor, env_cfg, exploration), break_when_any_done=True)
    env.close()
    obs, act, _ = episode_pairs(td, env_cfg)
    return obs, act


def log_rollout_video(run, actor, cfg, grader, seed: int, observer=None, name: str = "rollout.gif") -> None:
    """With `profile.video`: one sampled episode of `actor` as `media/<name>` (Hopper replayed offscreen;
    an Overcooked game as a grid drawing), the grader's ẑ of the window ending at each step drawn over
    it (no bars without a grader: an expert, built before any discriminator)."""
    if not cfg.profile.video:
        return
    import tempfile
    from pathlib import Path

    from styleshot.media.frames import hopper_gif, overcooked_gif

    obs, act = one_episode(actor, cfg.env, seed, cfg.evaluate.exploration, observer() if observer else None)
    embed = grader.embed if grader is not None else None
    every, steps, styles = cfg.profile.video_every, cfg.profile.video_steps, list(cfg.env.styles)
    with tempfile.TemporaryDirectory() as tmp:
        if cfg.env.name == "overcooked":
            path = overcooked_gif(obs.numpy(), act.numpy(), Path(tmp) / name, cfg.env.layout, styles, embed,
                                  cfg.reward.window, every, steps)
        else:
            path = hopper_gif(obs[:, :OBS_DIM].numpy(), act.numpy(), Path(tmp) / name, styles, embed,
                              cfg.reward.window, every, steps)
        run.log_artifact(path, "media")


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
    """Return and style metrics of `actor` under each grader ({"": the grader, "reward_disc": ...}):
    under `prefix/` for `evaluate.exploration` (sampled actions by default, as the dataset was
    collected), and the other view under `prefix/<other>/` (the policy's mode by default).
    `observer()` makes the transform an observe_style actor needs."""
    other = next(e for e in Exploration if e != cfg.evaluate.exploration)
    return (grade_view(actor, cfg, graders, target, seed, prefix, cfg.evaluate.exploration, observer)
            | grade_view(actor, cfg, graders, target, seed, f"{prefix}/{other}", other, observer))


def statistic_ratios(final: dict, prefix: str = "eval", base: str = "eval/base") -> dict:
    """Each behaviour statistic of `prefix`'s grading over the base's, in both views
    (`prefix/stats/<k>_ratio`, `prefix/<mode view>/stats/<k>_ratio`): the gait beside ẑ."""
    out = {}
    for view in ("", *(f"/{e}" for e in Exploration)):
        for key in [k for k in final if k.startswith(f"{prefix}{view}/stats/") and not k.endswith("_ratio")]:
            base_value = final.get(key.replace(prefix, base, 1))
            if base_value:
                out[f"{key}_ratio"] = final[key] / base_value
    return out


def grade_view(actor, cfg, graders: dict, target, seed: int, prefix: str, exploration, observer=None) -> dict:
    """`grade` for one way of acting."""
    returns, obs, act, statistics = rollout_windows(actor, cfg.env, cfg.profile.eval_episodes, seed, cfg.reward.window,
                                                    exploration, observer() if observer else None)
    out = {f"{prefix}/return": float(np.mean(returns)), f"{prefix}/return_std": float(np.std(returns))}
    out |= {f"{prefix}/stats/{k}": v for k, v in statistics.items()}
    if cfg.env.name == "overcooked":  # Table 4's success: a graded game in which the team delivered a soup
        out[f"{prefix}/success_rate"] = float(np.mean([r > 0 for r in returns]))
    if obs is None:
        return out
    for name, model in graders.items():
        out |= style_metrics(model.embed(obs, act), target, list(cfg.env.styles), f"{prefix}/{name}".rstrip("/"))
    return out


class TaskFloorSelector:
    """`finetune.probe.keep_best`: which of a fine-tune's periodic weights to keep (SAC or PPO). Each is graded on
    episodes of its own (seed `seed`, the same for every candidate; never the final grade's) by the
    reward's discriminator, never the grader. The starting weights (the base's) are a candidate too. The kept
    weights keep `floor` × the base's return in both views (sampled actions and the mode) and, among those, have
    the highest cos(ẑ, target) of the sampled view: so a fine-tune whose
    weights all fall below the floor, or none of which reads closer to the target than the base, gives the
    base back (`select/kept_frames` 0)."""

    def __init__(self, cfg, reward_disc, target, seed: int, base_actor, floor: float, observer=None):
        self.cfg, self.graders, self.target, self.seed, self.floor = cfg, {"reward_disc": reward_disc}, target, seed, floor
        self.observer = observer
        other = next(e for e in Exploration if e != cfg.evaluate.exploration)
        self.views = ("select", f"select/{other}")
        self.base = self.evaluate(base_actor)

    def evaluate(self, actor) -> dict:
        """`select/*`: return and style metrics of `actor` under the reward's discriminator, both views
        (the training's random streams are put back afterwards: grading reseeds them)."""
        state = random.getstate(), np.random.get_state(), torch.get_rng_state()
        try:
            return grade(actor, self.cfg, self.graders, self.target, self.seed, "select", self.observer)
        finally:
            random.setstate(state[0])
            np.random.set_state(state[1])
            torch.set_rng_state(state[2])

    def return_share(self, evaluation: dict) -> float:
        """The lower of the two views' returns as a share of the base's."""
        return min(evaluation[f"{v}/return"] / max(self.base[f"{v}/return"], 1e-8) for v in self.views)

    def score(self, evaluation: dict) -> tuple:
        """(keeps the floor, then cos of the sampled view; else the return share): larger is better."""
        share = self.return_share(evaluation)
        keeps = share >= self.floor
        return (keeps, evaluation.get("select/reward_disc/style_cos", -math.inf) if keeps else share)

    def kept_metrics(self, last: dict, kept_frames: int) -> dict:
        """What the run logs about the choice: the kept weights' frames, the last weights' scores, the base's
        (a style cos is NaN where every episode ended before its first whole window)."""
        cos = "select/reward_disc/style_cos"
        return {"select/kept_frames": float(kept_frames), "select/last_return_share": self.return_share(last),
                "select/last_style_cos": last.get(cos, math.nan), "select/base_style_cos": self.base.get(cos, math.nan),
                **{f"select/base/{k.removeprefix('select/')}": v for k, v in self.base.items() if k.endswith("/return")}}


def load_policy(policy_path, cfg, action_spec):
    """A saved policy to grade (the base as Original RL; an Overcooked team: both chefs as saved), SAC
    or PPO as the file says (a PPO fine-tune of the SAC base is graded in the SAC base's config)."""
    if cfg.env.name == "overcooked":
        from styleshot.algos.ppo import load_team_actor

        env = make_env(cfg.env, seed=cfg.seed, num_envs=1)
        actor = load_team_actor(policy_path, env)
        env.close()
        return actor
    return load_actor(policy_path, action_spec)


def observed_parts(actor, cfg, reward_disc) -> tuple[bool, bool]:
    """What an `observation_style` actor reads after the observation and ẑ, from its input width:
    (the window features, the last action). observe_style is Hopper's."""
    from torch import nn

    extra = next(m for m in actor.modules() if isinstance(m, nn.Linear)).in_features - OBS_DIM - len(cfg.env.styles)
    features = reward_disc.standardizer.width
    parts = {0: (False, False), ACT_DIM: (False, True), features: (True, False), features + ACT_DIM: (True, True)}
    if extra not in parts:
        raise StyleshotError(f"The policy reads {extra} inputs after the observation and ẑ: expected 0, {ACT_DIM} "
                             f"(the last action), {features} (the window features) or {features + ACT_DIM} (both).")
    return parts[extra]

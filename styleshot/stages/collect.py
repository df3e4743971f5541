"""Stage `collect`: the experts' rollouts in one HDF5 trajectory file (paper App. B).

Overcooked: each rule-based partner style (styleshot.envs.agents) plays player 0 beside the base
PPO team's player 1 (sampled), the same partner the fine-tune uses; a trajectory holds player 0's
`info["record"]` per step as its observations and its action index as its action.

Each Hopper expert (found or built through its content key) plays
`profile.trajectories_per_style` episodes side by side on the unshaped env, sampling its actions in
the env's action regime (its own draws, or its mode plus `env.regime_noise`): deterministic rollouts of one policy differ only by
Hopper's tiny reset noise, so they would give near-duplicate trajectories and a test split that
repeats the train split. Episodes end as the profile says (at smoke: 60 steps, no early
termination). The file's schema is in `styleshot.data`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from omegaconf import OmegaConf

from styleshot import StyleshotError
from styleshot.algos.common import seed_everything, view_sampler
from styleshot.algos.registry import load_actor
from styleshot.choices import Exploration
from styleshot.data import Trajectory, read_dataset, write_dataset
from styleshot.envs import make_env, max_episode_steps
from styleshot.envs.hopper import JUDGING_KEYS, EpisodeBatch
from styleshot.stages import experts, pretrain
from styleshot.store import cache, tracking

ARTIFACT = "dataset.h5"
SEED_OFFSET = 20_000  # collection envs are seeded away from training (seed) and evaluation (+10_000)


def content_key(cfg) -> str:
    if cfg.env.name == "overcooked":
        return overcooked_content_key(cfg)
    env = OmegaConf.to_container(cfg.env, resolve=True)
    env.pop("shaping", None)  # already in the experts' keys
    for key in JUDGING_KEYS:  # how rollouts are judged (stage=experts' margins)
        env.pop(key, None)
    env.pop("num_envs", None)  # rollouts run one env at a time
    sub = {"env": env, "trajectories_per_style": cfg.profile.trajectories_per_style,
           "exploration": "random", "seed": cfg.pipeline.seed}
    upstream = [experts.content_key(cfg, style) for style in cfg.env.styles]
    return cache.content_key("collect", sub, upstream, cfg.env.name, cfg.profile.name)


@torch.no_grad()
def rollouts(policy_path, env_cfg, episodes: int, seed: int, style: str) -> list[Trajectory]:
    """`episodes` sampled rollouts of the policy at `policy_path` on the unshaped env, side by side
    (`envs.hopper.EpisodeBatch`, episode i from env seed `seed + i`), in the env's action regime: the
    policy's own draws, or its mode plus `env.regime_noise` (`algos.common.action_sampler`)."""
    seed_everything(seed)
    env = EpisodeBatch(env_cfg, seed=seed, n=episodes)
    actor = load_actor(policy_path, env.action_spec_unbatched, "sac")
    played = env.play(view_sampler(actor, env_cfg, Exploration.random), max_episode_steps(env_cfg), record=True)
    env.close()
    return [Trajectory(observations=e["observation"].numpy(), actions=e["action"].numpy(), rewards=e["reward"].numpy(),
                       terminated=e["terminated"].numpy(), truncated=e["truncated"].numpy(), style=style)
            for e in played]


def overcooked_content_key(cfg) -> str:
    from dataclasses import asdict

    from styleshot.envs.agents import STYLE_BIASES

    pre = pretrain.prerequisite_cfg(cfg)
    env = OmegaConf.to_container(cfg.env, resolve=True)
    env.pop("num_envs", None)  # a speed knob: the partner rollouts play one game at a time
    sub = {"env": env,
           "trajectories_per_style": cfg.profile.trajectories_per_style,
           "agents": {style: asdict(STYLE_BIASES[style]) for style in cfg.env.styles},
           "partner": "base team, player 1, sampled", "seed": cfg.pipeline.seed}
    return cache.content_key("collect", sub, [pretrain.content_key(pre, pre.seed)], cfg.env.name, cfg.profile.name)


@torch.no_grad()
def partner_rollouts(env_cfg, team_policy, style: str, episodes: int, seed: int) -> list[Trajectory]:
    """`episodes` games of the rule agent `style` as player 0 beside the base team's player 1."""
    from tensordict import TensorDict
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from styleshot.algos.ppo import load_team_actor
    from styleshot.envs.agents import make_style_agent
    from styleshot.envs.overcooked import AGENTS, GROUP, pettingzoo_env

    seed_everything(seed)
    torchrl_env = make_env(env_cfg, seed=seed, num_envs=1)
    mate, game = load_team_actor(team_policy, torchrl_env), pettingzoo_env(torchrl_env)
    agent = make_style_agent(style, game, player=0, seed=seed)
    out = []
    with set_exploration_type(ExplorationType.RANDOM):
        for _ in range(episodes):
            obs, _ = game.reset()
            records, actions, rewards = [], [], []
            while game.agents:
                team_obs = torch.as_tensor(np.stack([obs[a] for a in AGENTS]))
                mate_action = int(mate(TensorDict({GROUP: TensorDict({"observation": team_obs}, [2])}, []))[GROUP, "action"][1])
                action = agent.act()
                obs, reward, _, _, info = game.step({AGENTS[0]: action, AGENTS[1]: mate_action})
                records.append(info[AGENTS[0]]["record"])
                actions.append(action)
                rewards.append(reward[AGENTS[0]])
            steps = len(records)
            out.append(Trajectory(observations=np.stack(records), actions=np.asarray(actions, np.float32)[:, None],
                                  rewards=np.asarray(rewards, np.float32), terminated=np.zeros(steps, bool),
                                  truncated=np.arange(steps) == steps - 1, style=style))
    torchrl_env.close()
    return out


FIELDS = ("observations", "actions", "rewards", "terminated", "truncated")  # a Trajectory's arrays


def save_progress(run, out_dir: Path, collected: dict) -> None:
    """The styles collected so far as the run's resume checkpoint (a weights-only file of tensors): a killed
    collection goes on from the next style, which is seeded on its own, so the file is the one a whole run writes."""
    from styleshot.algos.checkpoint import atomic_torch_save

    state = {"kind": "collect_state", "frames": sum(len(t) for trajs in collected.values() for t in trajs),
             "styles": {style: [{f: torch.as_tensor(getattr(t, f)) for f in FIELDS} for t in trajs]
                        for style, trajs in collected.items()}}
    run.log_checkpoint(atomic_torch_save(state, out_dir / "checkpoint.pt"))


def resumed_styles(resume_state: dict | None) -> dict:
    """{style: [Trajectory]} of a killed collection's checkpoint (empty for a fresh one)."""
    return {style: [Trajectory(**{f: t[f].numpy() for f in FIELDS}, style=style) for t in trajs]
            for style, trajs in (resume_state or {}).get("styles", {}).items()}


def build(cfg, run, out_dir: Path, resume_state: dict | None = None) -> Path:
    """Ensure every expert (Hopper) or the base team (Overcooked), roll each style out (a checkpoint after each, so
    a killed collection resumes at the next style), write the file atomically and log it."""
    collected = resumed_styles(resume_state)
    if cfg.env.name == "overcooked":
        team = pretrain.ensure(cfg)
        collect_style = lambda k, style: partner_rollouts(cfg.env, team, style, cfg.profile.trajectories_per_style,
                                                          cfg.pipeline.seed + SEED_OFFSET + 1000 * k)
    else:
        policies = experts.ensure_all(cfg)
        collect_style = lambda k, style: rollouts(policies[style], cfg.env, cfg.profile.trajectories_per_style,
                                                  cfg.pipeline.seed + SEED_OFFSET + 1000 * k, style)
    for k, style in enumerate(cfg.env.styles):
        if style not in collected:
            collected[style] = collect_style(k, style)
            save_progress(run, out_dir, collected)
    trajectories = [t for style in cfg.env.styles for t in collected[style]]
    log_summary(run, summary(trajectories, list(cfg.env.styles)))
    path = write_dataset(out_dir / ARTIFACT, trajectories, cfg.env.name, list(cfg.env.styles), content_key(cfg))
    run.log_artifact(path)
    return path


def ensure(cfg) -> Path:
    """The trajectory file of `cfg`'s experts: reused by content key, collected if missing (resumable by style)."""
    return cache.ensure(cfg, "collect", content_key(cfg), ARTIFACT,
                        lambda run, out_dir, resume_state=None: build(cfg, run, out_dir, resume_state), resumable=True)


def summary(trajectories: list[Trajectory], styles: list[str]) -> dict:
    """Per style: trajectories, mean length and mean return."""
    out = {}
    for style in styles:
        trajs = [t for t in trajectories if t.style == style]
        out[style] = {"trajectories": len(trajs), "mean_length": float(np.mean([len(t) for t in trajs])),
                      "mean_return": float(np.mean([t.rewards.sum() for t in trajs]))}
    return out


def log_summary(run, stats: dict) -> None:
    for style, row in stats.items():
        run.log_metrics({f"collect/{style}/{k}": v for k, v in row.items()}, step=0)


def run(cfg) -> dict:
    """The `stage=collect` job: ensure the dataset, log where it is and what it holds."""
    if cfg.env.name == "hopper" and cfg.algo.name != "sac":
        raise StyleshotError(f"stage=collect rolls out the SAC experts: use algo=sac, not algo={cfg.algo.name}.")
    path = ensure(cfg)
    data = read_dataset(path)
    stats = summary(data.trajectories, data.styles)
    with tracking.start_run(cfg, "collect") as run:
        run.set_tags({"styleshot.dataset_key": content_key(cfg)})
        log_summary(run, stats)
    print(f"collect: {sum(r['trajectories'] for r in stats.values())} trajectories in {path}")
    for style, row in stats.items():
        print(f"  {style:<8} {row['trajectories']:4d} trajectories, mean length {row['mean_length']:7.1f}, "
              f"mean return {row['mean_return']:8.1f}")
    return {"path": path, "summary": stats}

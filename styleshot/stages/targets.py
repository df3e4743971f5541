"""The target's own data: the (observation, action) pairs a baseline learns from and `finetune/method=anchored`
puts into the actor's loss, from the expert dataset (`stage=collect`) or from one demo."""

from __future__ import annotations

import numpy as np
import torch

from styleshot.data import read_dataset, split_indices
from styleshot.stages import collect, pretrain
from styleshot.styles import read_demo


def expert_pairs(cfg, style: str, split: str) -> tuple[torch.Tensor, torch.Tensor]:
    """(observations [N, D], actions [N, A]) of every step of `style`'s trajectories in `split` of the
    expert dataset (its train / val / test split by `pipeline.seed`, as the discriminator stage cuts it)."""
    data = read_dataset(collect.ensure(pretrain.prerequisite_cfg(cfg)), env=cfg.env.name, styles=list(cfg.env.styles))
    index = list(cfg.env.styles).index(style)
    chosen = [i for i in split_indices(data.labels, seed=cfg.pipeline.seed)[split] if data.labels[i] == index]
    obs = np.concatenate([data.trajectories[i].observations for i in chosen])
    act = np.concatenate([data.trajectories[i].actions for i in chosen])
    return torch.as_tensor(obs, dtype=torch.float32), torch.as_tensor(act, dtype=torch.float32)


def target_shares(cfg, target: np.ndarray) -> dict[str, float]:
    """Each expert style's share of the target's pairs: a named style's expert alone; a mix or a vector, each
    style in proportion to its entry of z (entries at 0 or below draw nothing)."""
    styles = list(cfg.env.styles)
    if cfg.style.kind == "named":
        return {cfg.style.name: 1.0}
    z = np.clip(np.asarray(target, dtype=float), 0.0, None)
    return {s: float(v / z.sum()) for s, v in zip(styles, z) if v > 0}


def anchor_sources(cfg, target: np.ndarray) -> tuple[list[tuple[torch.Tensor, torch.Tensor, float]], dict]:
    """finetune/method=anchored's pairs, (observations, actions, share) per source, and what to log about them:
    `style=demo` the demo itself; otherwise the experts' train-split episodes at `target_shares`."""
    if cfg.style.kind == "demo":
        obs, act = read_demo(cfg.style.demo, cfg.env, cfg.reward.window)
        return [(torch.from_numpy(obs), torch.from_numpy(act), 1.0)], {"anchor/pairs": float(len(obs)), "anchor/demonstrations": 1.0}
    shares = target_shares(cfg, target)
    sources = [(*expert_pairs(cfg, style, "train"), share) for style, share in shares.items()]
    info = {f"anchor/share_{style}": share for style, share in shares.items()}
    return sources, info | {"anchor/pairs": float(sum(len(obs) for obs, _, _ in sources))}


def target_windows(cfg, target: np.ndarray, features) -> tuple[torch.Tensor, torch.Tensor, dict]:
    """finetune/method=adversarial's target side: `features` (standardised window features) of every
    `reward.window`-step window of the demo, or of the experts' train-split episodes, and each window's probability
    (a source's share spread over its windows, as `anchor_sources`); what to log about them."""
    from styleshot.features import sliding_windows

    window = cfg.reward.window
    if cfg.style.kind == "demo":
        obs, act = read_demo(cfg.style.demo, cfg.env, window)
        episodes = {"demo": ([(obs, act)], 1.0)}
    else:
        data = read_dataset(collect.ensure(pretrain.prerequisite_cfg(cfg)), env=cfg.env.name, styles=list(cfg.env.styles))
        train = split_indices(data.labels, seed=cfg.pipeline.seed)["train"]
        styles = list(cfg.env.styles)
        episodes = {style: ([(data.trajectories[i].observations, data.trajectories[i].actions) for i in train
                             if data.labels[i] == styles.index(style)], share)
                    for style, share in target_shares(cfg, target).items()}
    columns, probabilities = [], []
    for runs, share in episodes.values():
        rows = [features(sliding_windows(torch.as_tensor(o, dtype=torch.float32), window),
                         sliding_windows(torch.as_tensor(a, dtype=torch.float32), window))
                for o, a in runs if len(o) >= window]
        rows = torch.cat(rows)
        columns.append(rows)
        probabilities.append(torch.full((len(rows),), share / len(rows)))
    info = {f"adversarial/share_{name}": share for name, (_, share) in episodes.items()}
    return torch.cat(columns), torch.cat(probabilities), info | {"adversarial/target_windows": float(sum(map(len, columns)))}

"""Policy and training-state files: what a trainer writes and what later stages load (no pickle)."""

from __future__ import annotations

import os
from pathlib import Path

import torch

from styleshot import StyleshotError
from styleshot.atomic import atomic_path


def actor_obs_key(actor) -> str:
    """The observation key an actor reads (`observation`, or `observation_style` with observe_style)."""
    return next(k for k in actor.in_keys if k not in ("loc", "scale"))


def policy_state(actor, algo_cfg, obs_dim: int, act_dim: int) -> dict:
    """What later stages load: the actor's weights, the shapes to rebuild it and the key it reads."""
    state = {"kind": "policy", "algo": algo_cfg.name, "actor": actor.state_dict(), "obs_dim": obs_dim,
             "act_dim": act_dim, "hidden_sizes": list(algo_cfg.hidden_sizes), "obs_key": actor_obs_key(actor)}
    if algo_cfg.name == "ppo":
        state["activation"] = algo_cfg.activation
    if isinstance(state["obs_key"], tuple):  # a multi-agent team's policy: (group, "observation")
        state["share_params"] = bool(algo_cfg.share_params)
    return state


def atomic_torch_save(obj, path: str | os.PathLike) -> Path:
    """torch.save, atomically (see `styleshot.atomic`)."""
    with atomic_path(path) as tmp:
        torch.save(obj, tmp)
    return Path(path)


def load_checkpoint(path: str | os.PathLike, algo: str | None = None) -> dict:
    """Load a checkpoint without pickle (weights_only), with one-sentence errors."""
    path = Path(path)
    if not path.is_file():
        raise StyleshotError(f"Checkpoint '{path}' does not exist: expected a .pt file written by styleshot.")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any unreadable file is the same user error
        raise StyleshotError(f"Checkpoint '{path}' could not be read ({type(exc).__name__}): it is truncated, corrupt "
                             "or not a styleshot .pt file.") from None
    if not isinstance(state, dict) or "kind" not in state:
        raise StyleshotError(f"Checkpoint '{path}' is not a styleshot checkpoint.")
    if algo is not None and state.get("algo") != algo:
        raise StyleshotError(f"Checkpoint '{path}' was written by algo={state.get('algo')}, not algo={algo}.")
    return state


def rng_state() -> dict:
    """Python's, numpy's and torch's random streams, in types a weights-only load reads back."""
    import random

    import numpy as np

    kind, keys, pos, has_gauss, gauss = np.random.get_state()
    return {"torch_rng": torch.get_rng_state(), "python_rng": random.getstate(),
            "numpy_rng": {"kind": kind, "keys": torch.as_tensor(keys.astype("int64")), "pos": int(pos),
                          "has_gauss": int(has_gauss), "gauss": float(gauss)}}


def set_rng_state(state: dict) -> None:
    """The streams of `rng_state` (a checkpoint written before numpy's and Python's were kept: torch's alone)."""
    import random

    import numpy as np

    torch.set_rng_state(state["torch_rng"])
    if "python_rng" in state:
        version, internal, gauss = state["python_rng"]
        random.setstate((version, tuple(internal), gauss))
    if "numpy_rng" in state:
        n = state["numpy_rng"]
        np.random.set_state((n["kind"], n["keys"].numpy().astype("uint32"), n["pos"], n["has_gauss"], n["gauss"]))


def load_train_state(path: str | os.PathLike, algo: str, styled: bool) -> dict:
    """The training state a `resume=` continues: a checkpoint.pt of `algo`'s loop, written by a run with a
    style reward (a fine-tune, `styled`) or without one (a base, an expert), in one sentence if not."""
    state = load_checkpoint(path, algo)
    if state["kind"] != "train_state":
        raise StyleshotError(f"Checkpoint '{path}' holds a policy, not a training state: resume from checkpoint.pt.")
    if state.get("styled", styled) != styled:  # a checkpoint written before `styled` was recorded: not checked
        builds = ("a style fine-tune", "a base or expert build")
        written, wanted = builds if state["styled"] else builds[::-1]
        raise StyleshotError(f"Checkpoint '{path}' is the training state of {written}; this command is {wanted}: "
                             f"resume from the checkpoint.pt its own run wrote.")
    return state


def saved_policy(path: str | os.PathLike, algo: str | None = None) -> dict:
    """The policy part of a policy.pt or checkpoint.pt (a training state holds one under `policy`)."""
    state = load_checkpoint(path, algo)
    return state["policy"] if state["kind"] == "train_state" else state

"""One demonstration: record it, read it, infer its z_target (paper §3.1, Alg. 2).

File formats (`style.demo=PATH`):

* ``.h5`` — the trajectory format of `styleshot.data` holding exactly ONE trajectory; its root
  ``styles`` attribute is the demo's own label (``["unknown"]`` when unlabelled), not the env's;
* ``.npz`` — arrays ``observations`` [T, obs_dim] and ``actions`` [T, act_dim].

Hopper: obs_dim 11, act_dim 3. Overcooked: player 0's `info["record"]` per step (obs_dim 36,
`styleshot.envs.overcooked.RECORD_FIELDS`) and its action index (act_dim 1).

z_target is the mean ẑ over the demo's 40-step windows (stride 1), L2-normalised, so the target
and the online ẑ of the style reward come from one feature distribution. Alg. 2's whole-trajectory
view (the demo resized to 200 steps) is logged beside it as `demo/alg2/*`, never mixed with it.

    python -m styleshot.demo record --policy outputs/.../policy.pt --out demo.h5 [--style speed]
        [--exploration random|deterministic] [--seed 0] [env=hopper profile=quick]
    python -m styleshot.demo record --policy TEAM/policy.pt --out demo.h5 --style cooperative env=overcooked
        (Overcooked: the rule-based partner style plays player 0 beside the team's player 1)
    python -m styleshot.demo show demo.h5 --out demo.gif [--strip strip.png] [env=overcooked]
        (the demo as an animated GIF: Hopper replayed offscreen, Overcooked drawn on its grid;
        --strip adds a row of 6 frames)
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

from styleshot import StyleshotError
from styleshot.data import RESIZE_LENGTH, Trajectory, read_dataset, resize_trajectory, write_dataset


def demo_dims(env_cfg) -> tuple[int, int]:
    """(obs_dim, act_dim) of a demo on this env."""
    if env_cfg.name == "overcooked":
        from styleshot.envs.overcooked import RECORD_FIELDS

        return len(RECORD_FIELDS), 1
    from styleshot.features import ACT_DIM, OBS_DIM

    return OBS_DIM, ACT_DIM


def read_demo(path, env_cfg, window: int) -> tuple[np.ndarray, np.ndarray]:
    """observations [T, obs_dim] and actions [T, act_dim] of ONE demo, checked against the env."""
    obs_dim, act_dim = demo_dims(env_cfg)

    path = Path(str(path))
    if not path.is_file():
        raise StyleshotError(f"Demo file {path} does not exist: expected a .h5 or .npz demonstration.")
    if path.suffix == ".npz":
        try:
            with np.load(path) as f:
                obs, act = np.asarray(f["observations"], np.float32), np.asarray(f["actions"], np.float32)
        except (KeyError, ValueError, OSError) as exc:
            raise StyleshotError(f"Demo file {path} is not an .npz with `observations` and `actions` ({exc}).") from None
    else:
        data = read_dataset(path, env=env_cfg.name)
        if len(data.trajectories) != 1:
            raise StyleshotError(f"Demo file {path} holds {len(data.trajectories)} trajectories: a demo is ONE trajectory.")
        obs, act = data.trajectories[0].observations, data.trajectories[0].actions
    if obs.ndim != 2 or act.ndim != 2 or len(obs) != len(act):
        raise StyleshotError(f"Demo file {path} needs observations [T, {obs_dim}] and actions [T, {act_dim}] of one "
                             f"length, got {list(obs.shape)} and {list(act.shape)}.")
    if len(obs) == 0:
        raise StyleshotError(f"Demo file {path} is empty: it has no steps.")
    if obs.shape[1] != obs_dim or act.shape[1] != act_dim:
        raise StyleshotError(f"Demo file {path} has {obs.shape[1]}-d observations and {act.shape[1]}-d actions, but "
                             f"env={env_cfg.name} has {obs_dim} and {act_dim}: it was recorded on another env.")
    if not (np.isfinite(obs).all() and np.isfinite(act).all()):
        raise StyleshotError(f"Demo file {path} contains NaN or inf values.")
    if len(obs) < window:
        raise StyleshotError(f"Demo file {path} has {len(obs)} steps, shorter than the {window}-step style window.")
    return obs, act


def infer_target(path, model, env_cfg) -> tuple[np.ndarray, dict]:
    """z_target of the demo at `path` (unit L2 norm), and its logged figures (ẑ, confidence, Alg. 2)."""
    from styleshot.features import sliding_windows

    obs, act = read_demo(path, env_cfg, model.window)
    o, a = torch.from_numpy(obs), torch.from_numpy(act)
    z = model.embed(sliding_windows(o, model.window), sliding_windows(a, model.window))
    mean = z.mean(dim=0)
    top = int(mean.argmax())
    info = {f"demo/style_vector_{s}": mean[k].item() for k, s in enumerate(model.styles)}
    info["demo/confidence"] = mean[top].item()  # the mean ẑ's largest component
    info["demo/agreement"] = (z.argmax(-1) == top).float().mean().item()  # windows voting for it
    info["demo/windows"] = float(len(z))
    whole_obs, whole_act = resize_trajectory(obs, act, RESIZE_LENGTH)
    whole = model.estimator.predict_proba(model.features(torch.from_numpy(whole_obs)[None], torch.from_numpy(whole_act)[None]))[0]
    info |= {f"demo/alg2/proba_{s}": float(p) for s, p in zip(model.styles, whole)}
    target = mean.numpy().astype(np.float64)
    return target / np.linalg.norm(target), info


@torch.no_grad()
def record(policy_path, out, env_cfg, seed: int = 0, style: str | None = None, algo: str | None = None,
           exploration: str = "random") -> Path:
    """Roll a policy checkpoint out once and write it as a one-trajectory demo. Actions are sampled
    (`exploration="random"`, as the experts' dataset was collected) or the policy's mode."""
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from styleshot.algos.registry import load_actor
    from styleshot.envs import make_env, max_episode_steps

    if exploration not in ("random", "deterministic"):
        raise StyleshotError(f"--exploration must be random or deterministic, got '{exploration}'.")
    if env_cfg.name == "overcooked":
        from styleshot.stages.collect import partner_rollouts

        if style not in env_cfg.styles:
            raise StyleshotError(f"An Overcooked demo needs --style, the partner style player 0 plays: one of "
                                 f"{', '.join(env_cfg.styles)}.")
        (traj,) = partner_rollouts(env_cfg, policy_path, style, episodes=1, seed=seed)
        return write_dataset(out, [traj], env_cfg.name, [style], config_key=f"demo:{Path(policy_path).name}")
    env = make_env(env_cfg, seed=seed, num_envs=1)
    actor = load_actor(policy_path, env.action_spec_unbatched, algo)
    torch.manual_seed(seed)
    mode = ExplorationType.RANDOM if exploration == "random" else ExplorationType.DETERMINISTIC
    with set_exploration_type(mode):
        td = env.rollout(max_episode_steps(env_cfg), actor, break_when_any_done=True)
    env.close()
    label = style or "unknown"
    traj = Trajectory(td["observation"].numpy(), td["action"].numpy(), td["next", "reward"].squeeze(-1).numpy(),
                      td["next", "terminated"].squeeze(-1).numpy(), td["next", "truncated"].squeeze(-1).numpy(), label)
    return write_dataset(out, [traj], env_cfg.name, [label], config_key=f"demo:{Path(policy_path).name}")


def expert_policy(cfg, style: str) -> Path:
    """The policy.pt of `cfg`'s chain expert of `style` (Hopper), reused by content key or built."""
    if cfg.env.name != "hopper" or style not in cfg.env.styles:
        raise StyleshotError(f"--expert names a Hopper expert: one of {', '.join(cfg.env.styles)} with env=hopper, "
                             f"got --expert {style} with env={cfg.env.name}.")
    from styleshot.stages import experts, pretrain

    return experts.ensure(pretrain.prerequisite_cfg(cfg), style)


def show(path, out, env_cfg, every: int = 2, strip=None) -> Path:
    """Replay a demo file into an animated GIF at `out`, and a strip of 6 frames as a PNG at `strip`
    when given: Hopper's observations set MuJoCo's state; an Overcooked demo's records are drawn on
    the layout's grid (both chefs, what they hold)."""
    from styleshot.media import frame_strip, hopper_gif, overcooked_gif, overcooked_strip

    if every < 1:
        raise StyleshotError(f"--every must be a whole number of steps, 1 or more, got {every}.")
    if Path(str(out)).suffix.lower() != ".gif":
        raise StyleshotError(f"--out must name a .gif file, got '{out}'.")
    obs, act = read_demo(path, env_cfg, window=1)
    if env_cfg.name == "overcooked":
        if strip:
            overcooked_strip(obs, strip, env_cfg.layout)
        return overcooked_gif(obs, act[:, 0], out, env_cfg.layout, list(env_cfg.styles), every=every)
    if strip:
        frame_strip(obs, strip)
    return hopper_gif(obs, act, out, list(env_cfg.styles), every=every)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m styleshot.demo", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    rec = sub.add_parser("record", help="write a one-trajectory demo from a policy checkpoint")
    who = rec.add_mutually_exclusive_group(required=True)
    who.add_argument("--policy", help="a policy.pt (or checkpoint.pt) written by styleshot")
    who.add_argument("--expert", help="the chain's expert of this style (Hopper; built if missing, in tracking.uri's store)")
    rec.add_argument("--out", required=True, help="the demo file to write (.h5)")
    rec.add_argument("--style", help="the demo's label, if known")
    rec.add_argument("--seed", type=int, default=0)
    rec.add_argument("--exploration", default="random", choices=["random", "deterministic"],
                     help="sample the actions (default, as the dataset was collected) or take the mode")
    rec.add_argument("overrides", nargs="*", help="Hydra overrides, e.g. env=hopper profile=smoke")
    sho = sub.add_parser("show", help="replay a demo file as an animated GIF")
    sho.add_argument("demo", help="the demo file (.h5 or .npz)")
    sho.add_argument("--out", required=True, help="the GIF to write")
    sho.add_argument("--every", type=int, default=2, help="render every n-th step (default 2)")
    sho.add_argument("--strip", help="also write a PNG strip of 6 frames here")
    sho.add_argument("overrides", nargs="*", help="Hydra overrides, e.g. env=hopper")
    args, rest = parser.parse_known_args(argv)  # Hydra overrides may also follow the options
    if [a for a in rest if a.startswith("-") or "=" not in a]:
        parser.parse_args(argv)  # argparse's own message for what is neither an option nor an override
    args.overrides = [*args.overrides, *rest]
    from styleshot.config import compose

    try:
        # --expert reads the chain from the MLflow store (the default one, or tracking.uri=...)
        cfg = compose((["tracking=mlflow"] if getattr(args, "expert", None) else []) + list(args.overrides))
        if args.command == "show":
            path = show(args.demo, args.out, cfg.env, args.every, args.strip)
        else:
            policy = args.policy or expert_policy(cfg, args.expert)
            path = record(policy, args.out, cfg.env, args.seed, args.style or args.expert, exploration=args.exploration)
    except StyleshotError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

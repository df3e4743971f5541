"""`python -m styleshot.demo`: record one demonstration from a policy, or show one as a GIF.

The command line only: reading a demo and inferring its z_target are library code in `styleshot.styles`
(`read_demo`, `infer_target`), which documents the two file formats (`.h5`, `.npz`).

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

import torch

from styleshot import StyleshotError
from styleshot.data import Trajectory, write_dataset
from styleshot.styles import read_demo


@torch.no_grad()
def record(policy_path, out, env_cfg, seed: int = 0, style: str | None = None, algo: str | None = None,
           exploration: str = "random") -> Path:
    """Roll a policy checkpoint out once and write it as a one-trajectory demo. Actions are sampled
    (`exploration="random"`, as the experts' dataset was collected) or the policy's mode."""
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from styleshot.algos.common import regime_policy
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
        td = env.rollout(max_episode_steps(env_cfg), regime_policy(actor, env_cfg, exploration), break_when_any_done=True)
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
    from styleshot.media.frames import frame_strip, hopper_gif, overcooked_gif, overcooked_strip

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
    from styleshot.atomic import check_writable
    from styleshot.config import compose

    try:
        # --expert reads the chain from the MLflow store (the default one, or tracking.uri=...)
        cfg = compose((["tracking=mlflow"] if getattr(args, "expert", None) else []) + list(args.overrides))
        check_writable(args.out, "--out")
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

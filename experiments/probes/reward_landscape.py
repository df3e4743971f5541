"""What the style reward asks of a policy and of one action (issue 17), from a built quick chain.

    python experiments/probes/reward_landscape.py tracking=mlflow tracking.uri=sqlite:///STORE/mlflow.db [profile=quick ...]

1. Per target style, the mean per-step reward at alpha 1 (cos^2 of the 40-step window's ẑ) on the
   base's last 50k replayed transitions and on each expert's dataset trajectories: the gain a policy
   that acts like the expert would collect, against what acting like the base collects.
2. For the smooth target, on 4,000 of the base's windows: the reward when only the last k actions are
   held at the one before them (k = 1: what one smoother action earns), and when every action is
   low-passed (a policy-level change).
The prerequisites are reused from the store (run it with the code that built them, or it rebuilds them).
"""

import sys

import torch
from tensordict import TensorDict

from styleshot.algos.checkpoint import load_checkpoint
from styleshot.config import compose
from styleshot.data import read_dataset
from styleshot.reward.transform import StyleReward, style_reward
from styleshot.stages import collect, discriminator, pretrain
from styleshot.styles import target_vector

STYLES = ["smooth", "energy", "posture", "speed"]


def main(overrides: list[str]) -> None:
    torch.set_num_threads(1)
    cfg = lambda style: compose(["experiment=steer_levers", f"style={style}", *overrides])  # noqa: E731
    disc = discriminator.ensure(cfg("smooth"))
    state = load_checkpoint(pretrain.ensure(cfg("smooth"), "checkpoint.pt"))
    buf = TensorDict(state["buffer"], batch_size=[state["buffer_len"]])[-50000:]
    data = read_dataset(collect.ensure(cfg("smooth")))
    print("target   | base buffer | " + " | ".join(f"{s} expert" for s in STYLES))
    for style in STYLES:
        target, _ = target_vector(cfg(style), disc)
        reward = StyleReward(disc.embed, target, cfg(style).reward.window, alpha=1.0)
        on_base = reward.score_sequence(buf["observation"], buf["action"], buf["next", "done"]).squeeze(-1)
        row = [on_base[on_base > 0].mean().item()]
        for expert in STYLES:
            per_step = []
            for traj in (t for t in data.trajectories if t.style == expert):
                obs, act = torch.as_tensor(traj.observations), torch.as_tensor(traj.actions)
                done = torch.zeros(len(obs), dtype=torch.bool)
                done[-1] = True
                per_step.append(reward.score_sequence(obs, act, done).squeeze(-1)[reward.window - 1:])
            row.append(torch.cat(per_step).mean().item())
        print(f"{style:8} | " + " | ".join(f"{v:.3f}" for v in row))

    target = torch.as_tensor(target_vector(cfg("smooth"), disc)[0], dtype=torch.float32)
    target = target / target.norm()
    L = cfg("smooth").reward.window
    done = buf["next", "done"].reshape(-1)
    ends = torch.tensor([t for t in range(L, len(buf)) if not done[t - L + 1:t].any()])[::10][:4000]
    rows = ends[:, None] + torch.arange(-L + 1, 1)
    obs, act = buf["observation"][rows], buf["action"][rows]
    score = lambda a: style_reward(disc.embed(obs, a).float(), target, "cos2", 1.0).mean().item()  # noqa: E731
    print(f"smooth target, {len(ends)} base windows: reward {score(act):.3f}")
    for k in (1, 5, 10, 20, L):
        held = act.clone()
        held[:, -k:] = act[:, -k - 1:-k] if k < L else act[:, :1]
        print(f"  last {k:2} actions held at the one before them: {score(held):.3f}")
    change = lambda a: (a[:, 1:] - a[:, :-1]).pow(2).sum(-1).mean().item()  # noqa: E731
    for w in (0.25, 0.5, 0.75):
        low = act.clone()
        for t in range(1, L):
            low[:, t] = (1 - w) * low[:, t] + w * low[:, t - 1]
        print(f"  every action low-passed, a_t <- {1 - w:.2f} a_t + {w:.2f} a_t-1: {score(low):.3f} "
              f"(mean |a_t - a_t-1|^2 {change(low):.3f}, base {change(act):.3f})")


if __name__ == "__main__":
    main(sys.argv[1:])

"""Stage `style_check` (Hopper): does the grader read the style space from behaviour, not from noise?

`python -m styleshot.run stage=style_check` rolls each expert and the base out acting both ways (sampled in
the env's action regime, and in the mode), has the grader (`discriminator.ensure_grader`) read every window,
and logs and prints the share of each policy's windows read as each style. The style space passes when

- each expert is named (read as its own style) in >= 80 % of its windows in both views, and
- the base's top style (the one most of its windows are read as) is the same in both views.
"""

from __future__ import annotations

from styleshot import StyleshotError
from styleshot.envs import make_env
from styleshot.grading import load_policy, rollout_windows
from styleshot.stages import discriminator, experts, pretrain
from styleshot.store import tracking

NAMED_SHARE = 0.8  # the share of an expert's windows the grader must read as its own style, in each view
VIEWS = experts.VIEWS  # sampled (in the env's action regime) and the mode, as an expert is judged


def read_shares(grader, actor, cfg, seed: int, exploration) -> tuple[dict, dict]:
    """({style: share of the windows the grader reads as that style}, the behaviour statistics) of
    `profile.eval_episodes` episodes of `actor` acting by `exploration`."""
    _, obs, act, statistics = rollout_windows(actor, cfg.env, cfg.profile.eval_episodes, seed, cfg.reward.window, exploration)
    if obs is None:
        raise StyleshotError(f"stage=style_check: no episode lasted reward.window={cfg.reward.window} steps, so the "
                             "grader has no window to read.")
    top = grader.embed(obs, act).argmax(-1)
    return {s: (top == k).float().mean().item() for k, s in enumerate(cfg.env.styles)}, statistics


def verdicts(shares: dict, styles: list[str]) -> dict:
    """Each expert's own share in its worse view, the base's top style in each view, and the two checks."""
    named = {s: min(shares[s, v][s] for v in VIEWS) for s in styles}
    base_top = {v: max(shares["base", v], key=shares["base", v].get) for v in VIEWS}
    return {"named": named, "base_top": base_top,
            "experts_named": all(named[s] >= NAMED_SHARE for s in styles),
            "base_agrees": len(set(base_top.values())) == 1}


def table(shares: dict, verdict: dict, styles: list[str]) -> str:
    lines = ["| policy | view | " + " | ".join(f"read as {s}" for s in styles) + " |",
             "|---|---|" + "---|" * len(styles)]
    for (name, view), row in shares.items():
        lines.append(f"| {name} | {view} | " + " | ".join(f"{row[s]:.2f}" for s in styles) + " |")
    lines.append(f"Each expert named in >= {NAMED_SHARE:.0%} of its windows in both views: "
                 + ("yes" if verdict["experts_named"] else "no") + " ("
                 + ", ".join(f"{s} {v:.2f}" for s, v in verdict["named"].items()) + ", the worse view).")
    lines.append("The base's top style the same in both views: " + ("yes" if verdict["base_agrees"] else "no")
                 + " (" + ", ".join(f"{v}: {s}" for v, s in verdict["base_top"].items()) + ").")
    return "\n".join(lines)


def run(cfg) -> dict:
    """The `stage=style_check` job: how the grader reads each expert and the base, in both views."""
    if cfg.env.name != "hopper" or cfg.algo.name != "sac":
        raise StyleshotError("stage=style_check reads the Hopper experts and their SAC base: use env=hopper algo=sac.")
    grader = discriminator.ensure_grader(cfg)
    policies = {"base": pretrain.ensure(experts.with_sac(cfg))} | experts.ensure_all(cfg)
    seed = cfg.seed + 10_000
    env = make_env(cfg.env, seed=seed, num_envs=1)
    spec = env.action_spec_unbatched
    env.close()
    shares, metrics = {}, {}
    with tracking.start_run(cfg, "style_check") as run:
        for name, path in policies.items():
            actor = load_policy(path, cfg, spec)
            for view, exploration in VIEWS.items():
                shares[name, view], statistics = read_shares(grader, actor, cfg, seed, exploration)
                metrics |= {f"check/{name}/{view}/read_as_{s}": v for s, v in shares[name, view].items()}
                metrics |= {f"check/{name}/{view}/stats/{k}": v for k, v in statistics.items()}
        verdict = verdicts(shares, list(cfg.env.styles))
        metrics |= {f"check/{s}/named": v for s, v in verdict["named"].items()}
        metrics |= {"check/experts_named": float(verdict["experts_named"]), "check/base_agrees": float(verdict["base_agrees"])}
        run.log_metrics(metrics, step=0)
        run.set_tags({f"styleshot.check.base_top.{v}": s for v, s in verdict["base_top"].items()})
    print(table(shares, verdict, list(cfg.env.styles)))
    return {"shares": shares, **verdict}

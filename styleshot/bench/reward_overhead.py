"""Collection env steps/s with StyleReward vs the same collection without it."""

from __future__ import annotations

import statistics
import time

from styleshot.bench.harness import interleaved
from styleshot.bench.synthetic import synthetic_style_model


def bench_reward_overhead(cfg, trials: int, frames: int = 2000, discriminator: str | None = None,
                          windows: int = 8000) -> dict:
    """Collection env-steps/s with StyleReward ÷ without, at the fine-tune's batch (`finetune.
    frames_per_batch`), same actor and env count, scoring as training does (`reward.scoring`). `--discriminator DIR` uses a saved discriminator
    (e.g. one downloaded from a `stage=discriminator` run) instead of `synthetic_style_model`."""
    from hydra.utils import instantiate

    from styleshot.algos.sac import make_collection_policy, make_sac_actor
    from styleshot.discriminator.model import StyleDiscriminator
    from styleshot.envs import make_env
    from styleshot.reward.transform import StyleReward

    from omegaconf import open_dict

    model = StyleDiscriminator.load(discriminator, env="hopper") if discriminator else synthetic_style_model(cfg, windows)
    target = [1.0] * len(cfg.env.styles)
    env_cfg = cfg.env.copy()
    with open_dict(env_cfg):  # an untrained actor falls within ~30 steps: never fill a 40-step window
        env_cfg.terminate_when_unhealthy = False
    plain = make_env(env_cfg, seed=0)
    transform = StyleReward(model.embed, target, cfg.reward.window, scoring=cfg.reward.scoring)
    styled = make_env(env_cfg, seed=0, style_reward=transform)
    filled = []
    actor = make_sac_actor(11, plain.action_spec_unbatched, cfg.algo.hidden_sizes)
    actor(plain.reset())
    fpb = int(cfg.finetune.frames_per_batch)

    def rate(env):
        collector = instantiate(cfg.algo.collector, total_frames=-1, init_random_frames=0, frames_per_batch=fpb)(
            create_env_fn=env, policy=make_collection_policy(actor))
        batches = iter(collector)
        next(batches)  # warm-up (and fills the style window)

        def run():
            t, done = time.perf_counter(), 0
            while done < frames:
                batch = next(batches)
                done += batch.numel()
                if "style_vector" in batch["next"].keys():
                    if transform.scoring == "batch":
                        transform.score_batch(batch)  # part of the cost: the trainer does it per batch
                    filled.append((batch["next", "style_vector"].sum(-1) > 0).float().mean().item())
            return done / (time.perf_counter() - t)
        return run

    result = interleaved("reward_overhead", rate(styled), rate(plain), trials, "env steps/s",
                         frames_per_batch=fpb, num_envs=int(cfg.env.num_envs), discriminator=model.name,
                         balls=len(getattr(model.estimator, "ball_centers_", [])),
                         source=discriminator or "synthetic", scoring=transform.scoring)
    result["scored_fraction"] = round(statistics.fmean(filled), 3)  # steps whose window was full
    return result

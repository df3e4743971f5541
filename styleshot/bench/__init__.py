"""Ratio benchmarks: `python -m styleshot.bench NAME|all [--trials N] [hydra overrides...]`.

Each prints one JSON line {name, value, baseline, ratio, ...}: the median of `--trials` trials
(at least 3), styleshot and its baseline measured interleaved in one process, on the configuration
that training uses (`profile=quick` unless overridden). See DESIGN §6 for the goals. This package
holds the `BENCHES` registry and `main`; the harness is `harness.interleaved`; each benchmark is one module.
"""

from __future__ import annotations

import argparse
import json
import sys

import torch

from styleshot.bench.collector import bench_collector
from styleshot.bench.discriminator_fit import bench_discriminator_fit
from styleshot.bench.discriminator_infer import bench_discriminator_infer
from styleshot.bench.harness import interleaved  # noqa: F401 (the harness, re-exported)
from styleshot.bench.overcooked_env import bench_overcooked_env
from styleshot.bench.reward_overhead import bench_reward_overhead
from styleshot.bench.rollout import bench_rollout
from styleshot.bench.sac_update import bench_sac_update
from styleshot.bench.synthetic import style_windows  # noqa: F401 (re-exported: tests use bench.style_windows)
from styleshot.config import compose

BENCHES = {"sac_update": bench_sac_update, "collector": bench_collector,
           "discriminator_infer": bench_discriminator_infer, "discriminator_fit": bench_discriminator_fit,
           "reward_overhead": bench_reward_overhead, "rollout": bench_rollout, "overcooked_env": bench_overcooked_env}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m styleshot.bench", description=__doc__.splitlines()[0])
    parser.add_argument("name", choices=[*BENCHES, "all"])
    parser.add_argument("--trials", type=int, default=5)
    parser.add_argument("--discriminator", help="reward_overhead: a saved StyleDiscriminator folder to time")
    parser.add_argument("overrides", nargs="*", help="Hydra overrides, e.g. env.num_envs=8")
    args = parser.parse_intermixed_args(sys.argv[1:] if argv is None else argv)
    if args.trials < 3:
        parser.error("--trials must be at least 3 (the median of 3 or more trials)")
    cfg = compose(args.overrides)
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    for name in BENCHES if args.name == "all" else [args.name]:
        extra = {"discriminator": args.discriminator} if name == "reward_overhead" else {}
        print(json.dumps(BENCHES[name](cfg, args.trials, **extra)), flush=True)
    return 0

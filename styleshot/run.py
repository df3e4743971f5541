"""Hydra entry point: `python -m styleshot.run [overrides] [-m sweep overrides]`.

Hydra 1.3.8's argparse stops at `-m` (hydra#3053), so `env=hopper -m seed=42,56,73` would fail
with "unrecognized arguments"; `main()` moves `-m`/`--multirun` to the front of argv first.
"""

from __future__ import annotations

import os
import re
import sys
from pathlib import Path

import hydra
from omegaconf import DictConfig

from styleshot import StyleshotError
from styleshot.config import register_configs

register_configs()

STAGES = ("pretrain", "experts", "collect", "discriminator", "finetune", "evaluate")
OVERCOOKED_STAGES = ("pretrain", "collect", "discriminator", "finetune", "evaluate")


def move_multirun_flag_first(argv: list[str]) -> list[str]:
    """['prog', 'a=1', '-m', 'b=1,2'] → ['prog', '-m', 'a=1', 'b=1,2']."""
    flags = [a for a in argv[1:] if a in ("-m", "--multirun")]
    rest = [a for a in argv[1:] if a not in ("-m", "--multirun")]
    return argv[:1] + flags[:1] + rest


CONF_DIR = Path(__file__).resolve().parents[1] / "conf"
CHECKED_GROUPS = ("env", "algo", "style", "discriminator", "schedule", "profile", "tracking", "experiment")


def check_group_options(argv: list[str]) -> None:
    """`env=nope` → one sentence naming the valid options (Hydra's own message is a page long).

    Only plain `group=a` or `group=a,b` overrides are checked; anything else is left to Hydra.
    """
    for arg in argv[1:]:
        group, sep, value = arg.partition("=")
        if not sep or group not in CHECKED_GROUPS or not re.fullmatch(r"[\w-]+(,[\w-]+)*", value):
            continue
        options = sorted(p.stem for p in (CONF_DIR / group).glob("*.yaml"))
        for name in value.split(","):
            if name not in options:
                raise StyleshotError(f"Unknown {group} '{name}': expected one of {', '.join(options)}.")


def validate(cfg: DictConfig) -> None:
    """Checks that need no training, done before any run is created."""
    from styleshot.styles import resolve_target

    if cfg.stage not in STAGES:
        raise StyleshotError(f"Unknown stage '{cfg.stage}': expected one of {', '.join(STAGES)}.")
    if cfg.env.name == "overcooked":
        from styleshot.envs.overcooked import check_settings

        check_settings(cfg.env.layout, cfg.env.horizon, cfg.env.observation)
    if cfg.style.kind in ("mix", "named", "vector"):
        resolve_target(cfg.style, cfg.env.styles)
    if cfg.env.name == "overcooked" and cfg.stage not in OVERCOOKED_STAGES:
        raise StyleshotError(f"env=overcooked has no stage={cfg.stage}: it runs stage="
                             f"{', '.join(OVERCOOKED_STAGES[:-1])} and {OVERCOOKED_STAGES[-1]}.")
    if cfg.env.name == "overcooked" and cfg.algo.name != "ppo":
        raise StyleshotError(f"env=overcooked trains with algo=ppo (a team of discrete-action agents), not algo={cfg.algo.name}.")
    if cfg.resume and not os.path.isfile(cfg.resume):
        raise StyleshotError(f"Checkpoint '{cfg.resume}' does not exist: expected a checkpoint.pt written by styleshot.")


def dispatch(cfg: DictConfig):
    """Validate, then run the stage's module (`styleshot.stages.<stage>.run`)."""
    import importlib

    validate(cfg)
    if cfg.threads:
        import torch

        torch.set_num_threads(cfg.threads)
    return importlib.import_module(f"styleshot.stages.{cfg.stage}").run(cfg)


@hydra.main(version_base="1.3", config_path="../conf", config_name="config")
def hydra_main(cfg: DictConfig):
    from hydra.core.hydra_config import HydraConfig

    try:
        dispatch(cfg)
    except StyleshotError as exc:
        if str(HydraConfig.get().mode) == "RunMode.MULTIRUN":
            raise  # Hydra marks this job failed; the other jobs still run
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)


def print_ui_hint() -> None:
    from styleshot.config import launch_dir

    db = os.path.join(launch_dir(), "mlruns", "mlflow.db")
    if os.path.exists(db):
        mlflow_cli = Path(sys.executable).parent / "mlflow"
        print(f"Browse the runs: {mlflow_cli if mlflow_cli.exists() else 'mlflow'} ui --backend-store-uri sqlite:///{db}")


def main() -> None:
    from styleshot.tracking import close_open_sweeps

    os.environ.setdefault("STYLESHOT_LAUNCH_DIR", os.getcwd())
    sys.argv = move_multirun_flag_first(sys.argv)
    try:
        check_group_options(sys.argv)
    except StyleshotError as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)
    ok = False
    try:
        hydra_main()
        ok = True
        if not any(a.startswith(("--cfg", "-c", "--help", "-h", "--info", "--shell")) for a in sys.argv[1:]):
            print_ui_hint()
    except SystemExit as exc:
        ok = exc.code in (0, None)
        raise
    finally:
        close_open_sweeps(failed=not ok)


if __name__ == "__main__":
    main()

"""Hydra entry point: `python -m styleshot.run [overrides] [-m sweep overrides]`.

Hydra 1.3.8's argparse stops at `-m` (hydra#3053), so `env=hopper -m seed=42,56,73` would fail
with "unrecognized arguments"; `main()` moves `-m`/`--multirun` to the front of argv first.
"""

from __future__ import annotations

import dataclasses
import os
import sys
from pathlib import Path

import hydra
from omegaconf import DictConfig

from styleshot import StyleshotError
from styleshot.config import ProbeConfig, register_configs

register_configs()

PROBES = Path(__file__).resolve().parents[1] / "experiments" / "probes" / "conf"  # the studies' own config tree
# The steering study's settings, moved under finetune.probe (issue 37): an old command is told the new key.
FROM_REWARD = ("observe_features", "observe_action", "normalize", "score_window", "credit")  # the rest were finetune.*
MOVED_KEYS = {f"{'reward' if f.name in FROM_REWARD else 'finetune'}.{f.name}": f"finetune.probe.{f.name}"
              for f in dataclasses.fields(ProbeConfig)}


def moved_or_probe(argv: list[str]) -> str | None:
    """One sentence for an override of a key that moved under finetune.probe, or for a probe's lever or recipe
    named without `--config-dir experiments/probes/conf`; None when there is neither."""
    with_probes = any(a == "--config-dir" or a.startswith(("--config-dir=", "-cd")) for a in argv)
    for arg in argv[1:]:
        key, _, value = arg.lstrip("+~").partition("=")
        if key in MOVED_KEYS:
            return (f"{key} is now {MOVED_KEYS[key]}: the steering study's settings moved under finetune.probe "
                    f"(write {MOVED_KEYS[key]}={value}).")
        if key in ("lever", "experiment") and not with_probes and (PROBES / key / f"{value}.yaml").is_file():
            return (f"{key}={value} is one of the steering study's probes, not a product option: add "
                    f"--config-dir experiments/probes/conf (from the repository's root).")
    return None


def move_multirun_flag_first(argv: list[str]) -> list[str]:
    """['prog', 'a=1', '-m', 'b=1,2'] → ['prog', '-m', 'a=1', 'b=1,2']."""
    flags = [a for a in argv[1:] if a in ("-m", "--multirun")]
    rest = [a for a in argv[1:] if a not in ("-m", "--multirun")]
    return argv[:1] + flags[:1] + rest


def dispatch(cfg: DictConfig):
    """Validate, then run the stage's module (`styleshot.stages.<stage>.run`)."""
    import importlib

    from styleshot.validation import validate

    validate(cfg)
    if cfg.threads:
        import torch

        torch.set_num_threads(cfg.threads)
    return importlib.import_module(f"styleshot.stages.{cfg.stage}").run(cfg)


@hydra.main(version_base="1.3", config_path="../conf", config_name="config")
def hydra_main(cfg: DictConfig):
    from hydra.core.hydra_config import HydraConfig

    from styleshot.interrupts import catch_interrupts

    catch_interrupts()  # also in a joblib worker, where the job runs in that process's main thread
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
    from styleshot.interrupts import catch_interrupts
    from styleshot.store.tracking import close_open_sweeps

    os.environ.setdefault("STYLESHOT_LAUNCH_DIR", os.getcwd())
    sys.argv = move_multirun_flag_first(sys.argv)
    if message := moved_or_probe(sys.argv):
        print(f"error: {message}", file=sys.stderr)
        sys.exit(2)
    catch_interrupts()
    ok, killed = False, False
    try:
        hydra_main()
        ok = True
        if not any(a.startswith(("--cfg", "-c", "--help", "-h", "--info", "--shell")) for a in sys.argv[1:]):
            print_ui_hint()
    except SystemExit as exc:
        ok = exc.code in (0, None)
        raise
    except KeyboardInterrupt:
        killed = True
        print("[styleshot] interrupted: the open runs end KILLED", file=sys.stderr)
        sys.exit(130)
    finally:
        close_open_sweeps(failed=not ok, killed=killed)


if __name__ == "__main__":
    main()

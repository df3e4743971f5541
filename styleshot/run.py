"""Hydra entry point: `python -m styleshot.run [overrides] [-m sweep overrides]`.

Hydra 1.3.8's argparse stops at `-m` (hydra#3053), so `env=hopper -m seed=42,56,73` would fail
with "unrecognized arguments"; `main()` moves `-m`/`--multirun` to the front of argv first.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import hydra
from omegaconf import DictConfig

from styleshot import StyleshotError
from styleshot.config import register_configs

register_configs()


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

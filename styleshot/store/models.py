"""Each trained policy as an MLflow Model: a pyfunc whose `predict(observations)` returns the actor's
deterministic actions, logged beside the run's policy.pt (the run's Models column in the UI).

    model = mlflow.pyfunc.load_model("models:/<model id>")       # the run's `styleshot.model_uri` tag
    actions = model.predict(observations)                         # float32 [batch, *observation shape]

The model is a model-from-code (`policy_model.py`, no pickled object): it rebuilds the actor from the
policy.pt artifact and the env config it was trained on (`model_config["env"]`), so loading it needs
styleshot installed, as serving any styleshot policy does.
"""

from __future__ import annotations

import contextlib
from pathlib import Path

import numpy as np

MODEL_NAME = "policy"
MODEL_CODE = Path(__file__).with_name("policy_model.py")


class PolicyModel:
    """The actor of a policy.pt for the env it acts in: `predict(observations)` → deterministic actions."""

    def __init__(self, policy_path, env_cfg):
        from styleshot.algos.checkpoint import actor_obs_key, saved_policy
        from styleshot.algos.registry import load_actor
        from styleshot.envs import make_env

        env = make_env(env_cfg, seed=0, num_envs=1)
        if env_cfg.name == "overcooked":  # both chefs as saved
            from styleshot.algos.ppo import load_team_actor

            self.actor = load_team_actor(policy_path, env).eval()
        else:
            self.actor = load_actor(policy_path, env.action_spec_unbatched).eval()
        self.obs_key = actor_obs_key(self.actor)
        features = (saved_policy(policy_path)["obs_dim"],)  # the observation, with z for an actor that reads it
        if isinstance(self.obs_key, tuple):  # a team: [agents, features]
            features = (*env.observation_spec_unbatched[self.obs_key].shape[:-1], *features)
        env.close()
        self.observation_shape = features

    def predict(self, observations) -> np.ndarray:
        """Deterministic actions for a batch of observations (or for one)."""
        import torch
        from tensordict import TensorDict
        from torchrl.envs.utils import ExplorationType, set_exploration_type

        obs = torch.as_tensor(np.asarray(observations, dtype=np.float32))
        if obs.dim() == len(self.observation_shape):
            obs = obs.unsqueeze(0)
        batch = TensorDict({self.obs_key: obs}, batch_size=obs.shape[:1])
        action_key = (*self.obs_key[:-1], "action") if isinstance(self.obs_key, tuple) else "action"
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            return self.actor(batch)[action_key].numpy()


@contextlib.contextmanager
def quiet():
    """MLflow's INFO lines on logging a model held back."""
    import logging

    loggers = [logging.getLogger(name) for name in ("mlflow.pyfunc", "mlflow.models")]
    levels = [logger.level for logger in loggers]
    for logger in loggers:
        logger.setLevel(logging.WARNING)
    try:
        yield
    finally:
        for logger, level in zip(loggers, levels):
            logger.setLevel(level)


@contextlib.contextmanager
def tracking_uri(uri: str):
    """MLflow's global tracking URI at `uri` while open (`Model.log` reads it, not a client's)."""
    import mlflow

    previous = mlflow.get_tracking_uri()
    mlflow.set_tracking_uri(uri)
    try:
        yield
    finally:
        mlflow.set_tracking_uri(previous)


def log_policy_model(uri: str, run_id: str, policy_path, env_cfg):
    """Log `policy_path` as run `run_id`'s MLflow Model `policy` (signature and input example from the env's
    observation); returns its ModelInfo."""
    import mlflow
    from mlflow.models import Model, infer_signature
    from omegaconf import OmegaConf

    env = OmegaConf.to_container(env_cfg, resolve=True, enum_to_str=True)
    model = PolicyModel(policy_path, env_cfg)
    example = np.zeros((2, *model.observation_shape), dtype=np.float32)
    signature = infer_signature(example, model.predict(example))
    with tracking_uri(uri), quiet():
        return Model.log(artifact_path=None, name=MODEL_NAME, flavor=mlflow.pyfunc, run_id=run_id,
                         python_model=str(MODEL_CODE), artifacts={"policy": str(policy_path)},
                         model_config={"env": env}, signature=signature, input_example=example,
                         pip_requirements=requirements())


def requirements() -> list[str]:
    """The packages the model's code imports, at the versions that logged it (no inference: it costs seconds)."""
    from importlib.metadata import PackageNotFoundError, version

    out = []
    for name in ("torch", "torchrl", "tensordict", "numpy", "mlflow", "omegaconf", "gymnasium", "mujoco"):
        try:
            out.append(f"{name}=={version(name)}")
        except PackageNotFoundError:
            pass
    return out

"""What SAC and PPO share: the tanh-Gaussian actor, warm starts, seeding, evaluation, episode metrics, progress."""

from __future__ import annotations

import random
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.envs.utils import ExplorationType, set_exploration_type
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal
from torchrl.modules.distributions.utils import safetanh_noeps
from tqdm import tqdm

from styleshot import StyleshotError
from styleshot.algos.checkpoint import actor_obs_key, atomic_torch_save, policy_state
from styleshot.choices import ActionRegime, Exploration
from styleshot.envs import max_episode_steps
from styleshot.envs.hopper import EpisodeBatch


def make_tanh_gaussian_actor(obs_dim: int, action_spec, hidden_sizes, activation=nn.ReLU,
                             return_log_prob: bool = False, obs_key: str = "observation") -> ProbabilisticActor:
    """MLP on `obs_key` → (loc, scale) → tanh-squashed Gaussian inside the action bounds (SAC and PPO)."""
    act_dim = action_spec.shape[-1]
    net = nn.Sequential(
        MLP(in_features=obs_dim, out_features=2 * act_dim, num_cells=list(hidden_sizes), activation_class=activation),
        NormalParamExtractor(scale_mapping="biased_softplus_1.0"),
    )
    module = TensorDictModule(net, in_keys=[obs_key], out_keys=["loc", "scale"])
    return ProbabilisticActor(
        module,
        in_keys=["loc", "scale"],
        spec=action_spec,
        distribution_class=TanhNormal,
        distribution_kwargs={"low": action_spec.space.low, "high": action_spec.space.high},
        return_log_prob=return_log_prob,
        default_interaction_type=ExplorationType.RANDOM,
    )


def widen_inputs(base: dict, target: dict, at: int, extra: int) -> dict:
    """`base` weights for `target`'s shapes, where some first layers take `extra` more inputs
    inserted at column `at`: the old columns keep their weights, the new ones start at zero, so
    the widened network computes exactly what the base did until it learns to use them."""
    out = {}
    for key, value in target.items():
        old = base[key]
        if old.shape == value.shape:
            out[key] = old
        elif old.shape[:-1] == value.shape[:-1] and value.shape[-1] == old.shape[-1] + extra:
            new = torch.zeros_like(value)
            new[..., :at] = old[..., :at]
            new[..., at + extra:] = old[..., at:]
            out[key] = new
        else:
            raise StyleshotError(f"Cannot widen '{key}' from {tuple(old.shape)} to {tuple(value.shape)}: "
                                 f"expected {extra} more inputs.")
    return out


TARGET_ENTROPY = "_target_entropy"  # SACLoss's buffer of the target entropy


def load_init_state(loss, init_state: dict, env, obs_key) -> None:
    """Warm-start `loss`'s networks from a base checkpoint; with observe_style (`obs_key` wider than
    `observation`) the extra ẑ inputs start at zero weight, so the policy first acts as the base did.
    A team (`obs_key` = (group, "observation")) trained with shared weights starts every agent as them.
    A SAC loss keeps its own target entropy (a buffer of the loss; `finetune.probe.target_entropy` sets it),
    not the base's."""
    state = dict(init_state["loss"])
    if TARGET_ENTROPY in state:
        state[TARGET_ENTROPY] = loss.target_entropy  # reading it registers the loss's own as the buffer
    if isinstance(obs_key, tuple):
        own = loss.state_dict()
        n_agents = env.observation_spec[obs_key].shape[0]
        shared = {k: v for k, v in state.items() if k in own and v.ndim + 1 == own[k].ndim}
        loss.load_state_dict({**state, **per_agent_weights(shared, n_agents)})
        return
    extra = env.observation_spec[obs_key].shape[-1] - env.observation_spec["observation"].shape[-1]
    if extra:
        state = widen_inputs(state, loss.state_dict(), env.observation_spec["observation"].shape[-1], extra)
    loss.load_state_dict(state)


def load_actor_weights(loss, init_state: dict) -> None:
    """Warm-start only `loss`'s actor from another algorithm's checkpoint (a PPO fine-tune of a SAC
    base: the same tanh-Gaussian actor, so the same `actor_network_params.*` entries)."""
    own = loss.state_dict()
    actor = {k: v for k, v in init_state["loss"].items() if k.startswith("actor_network_params.")}
    wrong = [k for k in own if k.startswith("actor_network_params.") and (k not in actor or actor[k].shape != own[k].shape)]
    if wrong:
        raise StyleshotError(f"The {init_state['algo']} base's actor does not fit this {type(loss).__name__}'s actor "
                             f"(first mismatch: '{wrong[0]}'): expected the base's hidden sizes and activation.")
    loss.load_state_dict(own | actor)


def per_agent_weights(shared: dict, n_agents: int) -> dict:
    """A shared-parameter team actor's state dict as a per-agent one: every agent starts as the shared
    net (a `MultiAgentMLP`'s weights gain a leading agent dimension when it does not share them)."""
    return {k: v.unsqueeze(0).repeat(n_agents, *([1] * v.ndim)) if ".params." in f".{k}" else v.clone()
            for k, v in shared.items()}


def seed_everything(seed: int) -> None:
    """Seed python, numpy and torch so a CPU smoke run repeats to the same numbers."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def episode_metrics(batch: TensorDictBase, prefix: str = "train", group: str | None = None) -> dict:
    """Mean return and length of the episodes that ended inside a collected batch (`group`: a
    multi-agent env's group, whose per-agent team returns are averaged over its agents)."""
    done = batch["next", "done"].squeeze(-1)
    if not done.any():
        return {}
    key = ("next", "episode_reward") if group is None else ("next", group, "episode_reward")
    returns = batch[key].reshape(*batch.shape, -1).mean(-1)[done]
    lengths = batch["next", "step_count"].squeeze(-1)[done].float()
    return {f"{prefix}/episode_return": returns.mean().item(), f"{prefix}/episode_length": lengths.mean().item()}


class TanhGaussianSampler(nn.Module):
    """Draws an action from the actor's own tanh-Gaussian, without building a distribution object;
    `mode=True`: its deterministic action (the tanh of the mean), as under ExplorationType.DETERMINISTIC.

    The same parameters and the same random draws as `ProbabilisticActor` + `TanhNormal` (tests
    check the actions are bit-identical); collection and evaluation only need the action, and
    skipping the distribution and tensordict plumbing makes a step about 1.7x cheaper.
    """

    def __init__(self, net: nn.Module, low: torch.Tensor, high: torch.Tensor, mode: bool = False):
        super().__init__()
        self.net = net
        self.mode = mode
        self.register_buffer("center", (high + low) / 2)
        self.register_buffer("half_range", (high - low) / 2)
        self.affine = bool((high != 1).any() or (low != -1).any())

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        loc, scale = self.net(observation)
        action = safetanh_noeps(loc if self.mode else torch.distributions.Normal(loc, scale).rsample())
        return self.center + self.half_range * action if self.affine else action


class ModeNoiseSampler(TanhGaussianSampler):
    """The actor's mode plus i.i.d. Gaussian noise of standard deviation `noise` in action units, clipped
    to the bounds: the `mode_noise` action regime, the same noise whatever the policy's own entropy."""

    def __init__(self, net: nn.Module, low: torch.Tensor, high: torch.Tensor, noise: float):
        super().__init__(net, low, high, mode=True)
        self.noise = float(noise)

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        mode = super().forward(observation)
        noisy = mode + self.noise * torch.randn_like(mode)
        return torch.clamp(noisy, self.center - self.half_range, self.center + self.half_range)


def action_sampler(actor: ProbabilisticActor, mode: bool = False, noise: float | None = None,
                   obs_key: str = "observation") -> TanhGaussianSampler:
    """`actor`'s network (reading `obs_key`) as a sampler, observations in and actions out: its own
    draws, its mode (`mode`), or its mode plus `noise` (`ModeNoiseSampler`)."""
    if actor_obs_key(actor) != obs_key:
        raise StyleshotError(f"An action sampler reads '{obs_key}'; this actor reads '{actor_obs_key(actor)}'.")
    spec = actor.spec["action"]
    net, low, high = actor.module[0].module, spec.space.low, spec.space.high
    return ModeNoiseSampler(net, low, high, noise) if noise is not None else TanhGaussianSampler(net, low, high, mode=mode)


def regime_noise(env_cfg) -> float | None:
    """The noise of the env's action regime (`env.action_regime=mode_noise`), or None: the policy's own draws."""
    return float(env_cfg.regime_noise) if env_cfg.get("action_regime") == ActionRegime.mode_noise else None


def view_sampler(actor: ProbabilisticActor, env_cfg, exploration: str) -> TanhGaussianSampler:
    """`action_sampler` of one view of a rollout collected or graded for style: the mode
    (`exploration=deterministic`), or the sampled view in the env's action regime."""
    if exploration == Exploration.deterministic:
        return action_sampler(actor, mode=True)
    return action_sampler(actor, noise=regime_noise(env_cfg))


def regime_policy(actor: ProbabilisticActor, env_cfg, exploration: str):
    """What a rollout collected or graded for style acts with, as a TorchRL policy: `actor` itself in its
    mode (`exploration=deterministic`, under the caller's exploration type) or sampling with the policy
    regime; with `mode_noise`, a `ModeNoiseSampler` on the actor's network in the sampled view."""
    noise = regime_noise(env_cfg)
    if exploration == Exploration.deterministic or noise is None:
        return actor
    key = actor_obs_key(actor)
    return TensorDictModule(action_sampler(actor, noise=noise, obs_key=key), in_keys=[key], out_keys=["action"])


@torch.no_grad()
def evaluate_policy(actor, env, episodes: int, max_steps: int, prefix: str = "eval", group: str | None = None,
                    deterministic: bool = True) -> dict:
    """Deterministic rollouts (`deterministic=False`: sampled actions): mean/std of the return and the
    mean episode length (`prefix/...`); in a multi-agent `group`, the team return (per-agent rewards
    averaged over the agents). `env`: a TorchRL env playing the episodes in turn, or a Hopper
    `EpisodeBatch` (`envs.make_eval_env`) playing them side by side."""
    returns, lengths = [], []
    key = ("next", "reward") if group is None else ("next", group, "reward")
    with set_exploration_type(ExplorationType.DETERMINISTIC if deterministic else ExplorationType.RANDOM):
        if isinstance(env, EpisodeBatch):  # Hopper: its episodes side by side, in batches of its size
            policy = action_sampler(actor, mode=deterministic)
            while len(returns) < episodes:
                for episode in env.play(policy, max_steps)[:episodes - len(returns)]:
                    returns.append(episode["return"])
                    lengths.append(episode["length"])
        for _ in range(episodes - len(returns)):
            td = env.rollout(max_steps, actor, break_when_any_done=True, auto_cast_to_device=True)
            returns.append(td[key].reshape(*td.shape, -1).mean(-1).sum().item())
            lengths.append(td.shape[-1])
    return {
        f"{prefix}/return": float(np.mean(returns)),
        f"{prefix}/return_std": float(np.std(returns)),
        f"{prefix}/episode_length": float(np.mean(lengths)),
    }


def eval_episodes(cfg) -> int:
    """Deterministic episodes an evaluation plays: the algo's `eval_episodes` where it sets one (the
    Overcooked team's 1: from the layout's fixed start, its mode policy plays the same game each time),
    else the profile's."""
    return cfg.algo.get("eval_episodes") or cfg.profile.eval_episodes


def finish_training(cfg, actor, eval_env, tracker, frames: int, metrics: dict, out_dir: Path,
                    obs_dim: int, act_dim: int, prefix: str = "eval", group: str | None = None,
                    evaluate: bool = True) -> dict:
    """After a training loop: the final deterministic evaluation (logged as `prefix/return`, ...;
    not with `evaluate=False`: a style fine-tune grades both views itself) and the policy file."""
    final = evaluate_policy(actor, eval_env, eval_episodes(cfg), max_episode_steps(cfg.env), prefix, group) \
        if evaluate else {}
    tracker.log_metrics(final, step=frames)
    policy_path = atomic_torch_save(policy_state(actor, cfg.algo, obs_dim, act_dim), out_dir / "policy.pt")
    return {"actor": actor, "frames": frames, "metrics": {**metrics, **final},
            "checkpoint": out_dir / "checkpoint.pt", "policy": policy_path}


class KeptWeights:
    """keep_best: the loss state of the best-scoring evaluation so far, with its score (larger is better: a number,
    or a selector's tuple) and frames; `state` is what a checkpoint stores (a resumed run goes on comparing)."""

    def __init__(self, state: dict | None = None):
        self.state = dict(state or {})
        if "return" in self.state:  # a checkpoint written before selectors: its score was the return
            self.state["score"] = self.state.pop("return")

    def consider(self, score, frames: int, loss) -> None:
        """Keep `loss`'s current state if `score` is the best yet."""
        if not self.state or score > self.state["score"]:
            self.state = {"score": score, "frames": frames,
                          "loss": {k: v.detach().clone() for k, v in loss.state_dict().items()}}

    def select(self, selector, actor, frames: int, loss) -> dict:
        """A style fine-tune's candidate: `actor` scored by `selector` (a `TaskFloorSelector`), kept if best; its scores."""
        evaluation = selector.evaluate(actor)
        self.consider(selector.score(evaluation), frames, loss)
        return evaluation

    def restore(self, loss) -> int:
        """Load the kept state into `loss`; the frames it was kept at."""
        loss.load_state_dict(self.state["loss"])
        return self.state["frames"]


def progress_bar(total: int, initial: int, enabled: bool, desc: str):
    return tqdm(total=total, initial=initial, disable=not enabled, desc=desc, unit="frame", dynamic_ncols=True)

"""The style reward (paper §3.2, Alg. 3) as a TorchRL transform.

`StyleReward` keeps, per sub-env, the last L (observation, action) pairs of the current episode.
Once a window is full it embeds it (features → standardiser → compiled discriminator → ẑ, under
no_grad, batched over the sub-envs whose window is full) and writes, as their own keys,
`style_vector` (ẑ; zeros until the window fills), `style_reward` (0 until then, so the env reward
stands alone, as in Alg. 3) and `env_reward`.

It scores either at every env step (`scoring="step"`), or once per collected batch
(`scoring="batch"`, the default for training): then the env step only writes placeholders and
`score_batch(batch)` embeds every full window of the batch in one call, the windows cut from the
batch plus the last L − 1 steps of the previous one, full where `step_count` ≥ L. Both give the same
windows and ẑ; the batch path costs one discriminator call per batch instead of one per step. The
policy never sees ẑ in either mode, so scoring after collection changes nothing it does.

The transform never mixes the two rewards: each training loop forms Eq. 3,
`reward = env_reward + s_w · style_reward` (`styleshot.reward.training`; `reward.env_weight` scales the
first term), in one line of its own: SAC on every sampled minibatch (the buffer keeps both rewards
unweighted, so each sample gets the current s_w), PPO on each collected batch before GAE. What a window
pays is `StyleReward.window_reward`, the one place a subclass changes it (`styleshot.reward.credit`).
"""

from __future__ import annotations

import math
from typing import Callable

import torch
from tensordict import TensorDictBase
from torch import Tensor
from torchrl.data import Bounded, Unbounded
from torchrl.envs import Transform

from styleshot.choices import RewardKind, Scoring

OBSERVATION_STYLE = "observation_style"  # reward.observe_style: the observation followed by the running ẑ


def style_reward(z_hat: Tensor, target: Tensor, kind: str = "cos2", alpha: float = 0.4) -> Tensor:
    """Reward [B] of ẑ [B, d] against a target [d]: α·cos(ẑ, z)², or Alg. 3's 1 − ‖ẑ − z‖/√d.

    ẑ is a probability vector, so the distance compares it with the target scaled onto the simplex
    (z / Σz, as `eval/style_mse` does): the reward peaks, at 1, where ẑ is the requested mix. Against
    the L2-normalised target it would peak away from it (no ẑ on the simplex has unit norm but a one-hot).
    """
    if kind == RewardKind.cos2:
        return alpha * torch.nn.functional.cosine_similarity(z_hat, target.expand_as(z_hat), dim=-1, eps=1e-12).square()
    return 1.0 - (z_hat - target / target.sum()).norm(dim=-1) / math.sqrt(target.shape[-1])


class StyleReward(Transform):
    """Writes `env_reward`, `style_reward` and `style_vector` beside the env's own `reward`.

    `embed(obs [N, L, *], act [N, L, *]) -> ẑ [N, d]` is the fitted discriminator's fast path.
    `observe=True` (reward.observe_style, step scoring only) also writes `observation_style`, the
    observation followed by the running ẑ of the window that ends at the last action (zeros until it
    fills), for an actor and critic that see the style so far. `features(obs, act) -> [N, feature_dim]`
    (finetune.probe.observe_features: the window's standardised features) appends those after ẑ, so that the
    critic can predict the next windows' score from the statistics it is made of. `action_dim=A`
    (finetune.probe.observe_action) appends the action just taken last, so that a style of action changes is a
    function of what the networks read (zeros at a reset).

    `in_keys` name the (observation, action) pair the features read. A multi-agent env scores one
    agent: `agent=i` picks entry i of the agent dimension (the one after the batch dimensions).
    `obs_after_step=True` pairs each action with the observation written by its own step (Overcooked's
    `info["record"]`, which reports what the action did), as its dataset pairs them.
    """

    def __init__(self, embed: Callable[[Tensor, Tensor], Tensor], target, window: int = 40,
                 alpha: float = 0.4, kind: str = "cos2",
                 in_keys: tuple = ("observation", "action"), scoring: str = "step",
                 observe: bool = False, agent: int | None = None, obs_after_step: bool = False,
                 reward_key="reward", features: Callable[[Tensor, Tensor], Tensor] | None = None,
                 feature_dim: int = 0, action_dim: int = 0):
        super().__init__(in_keys=[], out_keys=[])
        kind, scoring = RewardKind(kind), Scoring(scoring)  # the config's schema names the valid values
        if window < 2:
            raise ValueError(f"window must be at least 2 steps, got {window}.")
        if observe and (scoring != Scoring.step or agent is not None or obs_after_step):
            raise ValueError("observe=True needs step scoring in a single-agent env that scores its own observation.")
        if (features is not None or action_dim) and not observe:
            raise ValueError("features and actions are observed only with observe=True.")
        self.action_dim = int(action_dim)
        self.features, self.feature_dim = features, int(feature_dim) if features is not None else 0
        self.agent, self.obs_after_step, self.reward_key = agent, obs_after_step, reward_key
        target = torch.as_tensor(target, dtype=torch.float32).flatten()
        self.observe = observe
        self.embed, self.window, self.alpha, self.kind = embed, int(window), float(alpha), kind
        self.obs_key, self.action_key, self.scoring = *in_keys, scoring
        self.register_buffer("target", target / target.norm())
        self._obs = self._act = self._count = None
        self._carry = None  # scoring="batch": the last L - 1 (obs, act) of the previous batch, per sub-env

    def _pair(self, obs: Tensor, act: Tensor, batch_shape) -> tuple[Tensor, Tensor]:
        """The scored agent's observation [*batch, D] and action [*batch, A] (float)."""
        if self.agent is not None:
            dim = len(batch_shape)
            obs, act = obs.select(dim, self.agent), act.select(dim, self.agent)
        if act.ndim == len(batch_shape):  # a categorical action index
            act = act.unsqueeze(-1)
        return obs, act.to(torch.float32)

    def _env_reward(self, nxt: TensorDictBase) -> Tensor:
        """The scored agent's env reward [*batch, 1]."""
        reward = nxt[self.reward_key]
        return reward if self.agent is None else reward.select(len(nxt.batch_size), self.agent)

    def _clear(self, mask: Tensor | None) -> None:
        if self._count is not None:
            if mask is None:
                self._count.zero_()
            else:
                self._count[mask.reshape(-1)] = 0

    def _reset(self, tensordict, tensordict_reset):
        self._clear(tensordict.get("_reset", None) if tensordict is not None else None)
        shape = tensordict_reset.batch_size
        tensordict_reset.set("env_reward", torch.zeros(*shape, 1))
        tensordict_reset.set("style_reward", torch.zeros(*shape, 1))
        tensordict_reset.set("style_vector", torch.zeros(*shape, self.target.shape[0]))
        if self.observe:
            observed = torch.zeros(*shape, self.observed_dim)
            tensordict_reset.set(OBSERVATION_STYLE, torch.cat([tensordict_reset[self.obs_key], observed], -1))
        return tensordict_reset

    @torch.no_grad()
    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        if self.scoring == Scoring.batch:  # placeholders; score_batch fills them
            shape = next_tensordict.batch_size
            next_tensordict.set("env_reward", self._env_reward(next_tensordict))
            next_tensordict.set("style_reward", torch.zeros(*shape, 1))
            next_tensordict.set("style_vector", torch.zeros(*shape, self.target.shape[0]))
            return next_tensordict
        obs, act = self._pair((next_tensordict if self.obs_after_step else tensordict)[self.obs_key],
                              tensordict[self.action_key], next_tensordict.batch_size)
        batch = obs.shape[:-1]
        obs, act = obs.reshape(-1, obs.shape[-1]), act.reshape(-1, act.shape[-1])
        if self._obs is None or self._obs.shape[0] != obs.shape[0]:
            n = obs.shape[0]
            self._obs = obs.new_zeros(n, self.window, obs.shape[-1])
            self._act = act.new_zeros(n, self.window, act.shape[-1])
            self._count = torch.zeros(n, dtype=torch.long)
        self._obs = torch.cat([self._obs[:, 1:], obs.unsqueeze(1)], dim=1)
        self._act = torch.cat([self._act[:, 1:], act.unsqueeze(1)], dim=1)
        self._count += 1
        full = self._count >= self.window
        z = obs.new_zeros(obs.shape[0], self.target.shape[0])
        r = obs.new_zeros(obs.shape[0])
        if full.all():
            z = self.embed(self._obs, self._act).to(z)
            r = self.window_reward(z, self._obs, self._act)
        elif full.any():
            z[full] = self.embed(self._obs[full], self._act[full]).to(z)
            r[full] = self.window_reward(z[full], self._obs[full], self._act[full])
        env_reward = self._env_reward(next_tensordict)
        style = r.reshape(*batch, 1)
        next_tensordict.set("env_reward", env_reward)
        next_tensordict.set("style_reward", style)
        next_tensordict.set("style_vector", z.reshape(*batch, -1))
        if self.observe:
            observed = [next_tensordict["style_vector"]]
            if self.features is not None:
                f = obs.new_zeros(obs.shape[0], self.feature_dim)
                if full.any():
                    f[full] = self.features(self._obs[full], self._act[full]).to(f)
                observed.append(f.reshape(*batch, -1))
            if self.action_dim:
                observed.append(act.reshape(*batch, -1))
            next_tensordict.set(OBSERVATION_STYLE, torch.cat([next_tensordict[self.obs_key], *observed], -1))
        return next_tensordict

    def window_reward(self, z: Tensor, obs: Tensor, act: Tensor) -> Tensor:
        """The reward [N] of N full windows, obs [N, L, D] and act [N, L, A], whose ẑ is z [N, d]: the paper's
        α·cos²(ẑ, z) (or Alg. 3's distance). Both scoring paths and the relabeling of stored transitions pay
        through it, so a subclass that pays otherwise for the same windows (`finetune.probe.credit`) overrides it alone."""
        return style_reward(z, self.target, self.kind, self.alpha)

    @torch.no_grad()
    def score_batch(self, batch: TensorDictBase) -> TensorDictBase:
        """scoring="batch": fill the style keys of a collected batch ([T] or [n_envs, T]) in place."""
        td = batch if batch.ndim == 2 else batch.unsqueeze(0)
        obs, act = self._pair(td["next", self.obs_key] if self.obs_after_step else td[self.obs_key],
                              td[self.action_key], td.shape)
        steps = td["next", "step_count"].reshape(td.shape)  # pairs in this episode so far, this one included
        n, lag = obs.shape[0], self.window - 1
        if self._carry is None or self._carry[0].shape[0] != n:
            self._carry = (obs.new_zeros(n, lag, obs.shape[-1]), act.new_zeros(n, lag, act.shape[-1]))
        seq_obs, seq_act = torch.cat([self._carry[0], obs], 1), torch.cat([self._carry[1], act], 1)
        self._carry = (seq_obs[:, -lag:], seq_act[:, -lag:])
        full = steps >= self.window
        z = obs.new_zeros(*td.shape, self.target.shape[0])
        r = obs.new_zeros(td.shape)
        if full.any():
            windows = lambda seq: seq.unfold(1, self.window, 1).movedim(-1, 2)[full]  # noqa: E731 [N, L, D]
            window_obs, window_act = windows(seq_obs), windows(seq_act)
            z[full] = self.embed(window_obs, window_act).to(z)
            r[full] = self.window_reward(z[full], window_obs, window_act)
        nxt = batch["next"]
        style = r.reshape(*batch.shape, 1)
        nxt.set("style_vector", z.reshape(*batch.shape, -1))
        nxt.set("style_reward", style)
        return batch

    @torch.no_grad()
    def score_sequence(self, obs: Tensor, act: Tensor, done: Tensor, chunk: int = 4096) -> Tensor:
        """The style reward [T, 1] of a stored single-env sequence (a replay buffer's transitions in
        collection order; `done` [T] ends an episode after its step), as this transform writes it during
        collection: 0 until an episode's window fills, then the reward of the window ending at each step.
        Relabels transitions collected without the transform (finetune.base_buffer_frames)."""
        return self.relabel_sequence(obs, act, done, chunk)[0]

    @torch.no_grad()
    def relabel_sequence(self, obs: Tensor, act: Tensor, done: Tensor, chunk: int = 4096) -> tuple[Tensor, Tensor | None]:
        """`score_sequence`'s reward [T, 1] and, for an observing transform (observe=True), what it appends
        to the observation after each step [T, K (+ F)]: ẑ of the window ending there (and its features),
        zeros until the window fills (and the action taken there); None otherwise. One embedding per
        window serves both."""
        if self.agent is not None or self.obs_after_step:
            raise ValueError("score_sequence scores a single agent's (observation, action) pairs.")
        obs, act = obs.to(torch.float32), act.to(torch.float32)
        done = done.reshape(-1).bool()
        T = done.shape[0]
        index = torch.arange(T)
        first = torch.cummax(torch.where(episode_starts(done), index, torch.zeros_like(index)), 0).values
        count = index - first + 1  # pairs in this episode so far, this one included (`step_count`)
        ends = torch.nonzero(count >= self.window).flatten()  # steps whose window is full
        r = obs.new_zeros(T)
        observed = obs.new_zeros(T, self.observed_dim) if self.observe else None
        offsets = torch.arange(-self.window + 1, 1)
        for part in ends.split(chunk):
            rows = part[:, None] + offsets  # [N, L]: the window ending at each step
            window_obs, window_act = obs[rows], act[rows]
            z = self.embed(window_obs, window_act).to(r)
            r[part] = self.window_reward(z, window_obs, window_act)
            if observed is not None:
                columns = [z] if self.features is None else [z, self.features(window_obs, window_act).to(r)]
                observed[part, :len(self.target) + self.feature_dim] = torch.cat(columns, -1)
        if self.action_dim:  # the last action is known from the first step on
            observed[:, -self.action_dim:] = act
        return r.unsqueeze(-1), observed

    @property
    def observed_dim(self) -> int:
        """Columns appended after the observation (observe=True): ẑ, then the features, then the last action."""
        return self.target.shape[0] + self.feature_dim + self.action_dim

    def transform_observation_spec(self, observation_spec):
        shape, device = observation_spec.shape, observation_spec.device
        observation_spec["env_reward"] = Unbounded(shape=(*shape, 1), dtype=torch.float32, device=device)
        observation_spec["style_reward"] = Unbounded(shape=(*shape, 1), dtype=torch.float32, device=device)
        observation_spec["style_vector"] = Bounded(0.0, 1.0, shape=(*shape, self.target.shape[0]),
                                                   dtype=torch.float32, device=device)
        if self.observe:
            width = observation_spec[self.obs_key].shape[-1] + self.observed_dim
            observation_spec[OBSERVATION_STYLE] = Unbounded(shape=(*shape, width), dtype=torch.float32, device=device)
        return observation_spec


def episode_starts(done: Tensor) -> Tensor:
    """[T] bool: the first step of each episode of a single-env sequence whose `done` [T] ends one."""
    done = done.reshape(-1).bool()
    starts = torch.zeros_like(done)
    starts[0] = True
    starts[1:] = done[:-1]
    return starts

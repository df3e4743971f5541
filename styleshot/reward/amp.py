"""`finetune/method=adversarial`: a style reward from a discriminator trained online between the target's windows
and the policy's own (AMP, Peng et al. 2021; DAC, Kostrikov et al. 2019).

D maps a window's standardised features (the GB's own inputs, `styleshot.discriminator.model.window_features`) to a
score, trained as a least-squares GAN (AMP): the target's windows toward +1, the policy's toward −1, with a gradient
penalty on the target's windows. The policy's side mixes each collected batch's windows with a replay of the earlier
ones (AMP's replay of past policy samples), so D does not forget where the policy was. A window pays
α · max(0, 1 − ¼ (D − 1)²), in [0, α], like the paper's α · cos². SAC stores each step's window features in its
replay buffer and every sampled minibatch is paid by the current D (`relabel`, DAC), so no reward is stale; the env
reward is scaled by its running mean |r| (`StyleTraining.normalize`), so the two terms are comparable (AMP weighs them
0.5 / 0.5: α = 1 at a weight of 1).
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torch import Tensor, nn
from torchrl.modules import MLP

from styleshot.reward.transform import StyleReward

FEATURES_KEY, FULL_KEY = "style_features", "style_full"  # what the buffer keeps for `relabel`


class AdversarialStyleReward(StyleReward):
    """The paper's transform (ẑ is still written, for the logs) paying D's reward instead of α · cos² (see module).

    `features(obs [N, L, D], act [N, L, A]) -> [N, F]`: the standardised window features. `target_features` [M, F]:
    the target's windows, drawn with `target_probabilities` [M]."""

    buffer_keys = (FEATURES_KEY, FULL_KEY)  # the `next` entries SAC's buffer keeps for `relabel`

    def __init__(self, embed, target, window: int, features, target_features: Tensor, target_probabilities: Tensor, *,
                 alpha: float, hidden_sizes, lr: float, updates_per_batch: int, batch_size: int, grad_penalty: float,
                 replay_windows: int, warmup_updates: int, seed: int, **inputs):
        super().__init__(embed, target, window, alpha=alpha, scoring="batch", **inputs)
        self.window_features = features
        self.target_features, self.target_probabilities = target_features.float(), target_probabilities.float()
        with torch.random.fork_rng():  # D's initial weights from `seed`, the training's stream untouched
            torch.manual_seed(seed)
            self.discriminator = MLP(in_features=target_features.shape[-1], out_features=1,
                                     num_cells=list(hidden_sizes), activation_class=nn.ReLU)
        self.optimizer = torch.optim.Adam(self.discriminator.parameters(), lr=lr)
        self.updates_per_batch, self.batch_size, self.grad_penalty = updates_per_batch, batch_size, grad_penalty
        self.warmup_updates = warmup_updates
        self.replay = target_features.new_zeros(replay_windows, target_features.shape[-1])
        self.replay_len, self.replay_next = 0, 0
        self.generator = torch.Generator().manual_seed(seed)
        self.last = {}

    # D and its training
    def score(self, features: Tensor) -> Tensor:
        return self.discriminator(features).squeeze(-1)

    @torch.no_grad()
    def reward_of(self, features: Tensor) -> Tensor:
        """α · max(0, 1 − ¼ (D − 1)²) [N] of windows' standardised features [N, F]."""
        return self.alpha * (1 - 0.25 * (self.score(features) - 1).square()).clamp(min=0)

    def remember(self, features: Tensor) -> None:
        """The policy's windows into the replay (a ring of `replay_windows`)."""
        for row in features.split(len(self.replay)):
            n, start = len(row), self.replay_next
            index = (torch.arange(n) + start) % len(self.replay)
            self.replay[index] = row
            self.replay_next = (start + n) % len(self.replay)
            self.replay_len = min(self.replay_len + n, len(self.replay))

    def update(self, policy_features: Tensor) -> None:
        """One LSGAN step: a minibatch of the target's windows against half fresh, half replayed policy windows."""
        n = self.batch_size
        real = self.target_features[torch.multinomial(self.target_probabilities, n, replacement=True, generator=self.generator)]
        fresh = policy_features[torch.randint(len(policy_features), (n // 2,), generator=self.generator)]
        old = self.replay[torch.randint(max(self.replay_len, 1), (n - n // 2,), generator=self.generator)] \
            if self.replay_len else policy_features[torch.randint(len(policy_features), (n - n // 2,), generator=self.generator)]
        fake = torch.cat([fresh, old])
        with torch.enable_grad():
            real = real.clone().requires_grad_(True)
            d_real, d_fake = self.score(real), self.score(fake)
            loss = 0.5 * ((d_real - 1).square().mean() + (d_fake + 1).square().mean())
            if self.grad_penalty:
                grad, = torch.autograd.grad(d_real.sum(), real, create_graph=True)
                loss = loss + 0.5 * self.grad_penalty * grad.square().sum(-1).mean()
            self.optimizer.zero_grad()
            loss.backward()
            self.optimizer.step()
        self.last = {"train/adversarial_loss": loss.item(), "train/adversarial_d_target": d_real.mean().item(),
                     "train/adversarial_d_policy": d_fake.mean().item()}

    # The transform's hooks
    def window_reward(self, z: Tensor, obs: Tensor, act: Tensor) -> Tensor:
        return self.reward_of(self.window_features(obs, act))

    @torch.no_grad()
    def score_batch(self, batch: TensorDictBase) -> TensorDictBase:
        """D first learns the batch's full windows apart from the target's (`updates_per_batch` steps), they join the
        replay, then the batch is scored by it; each step's window features are written for `relabel`."""
        td = batch if batch.ndim == 2 else batch.unsqueeze(0)
        obs, act = self._pair(td["next", self.obs_key] if self.obs_after_step else td[self.obs_key],
                              td[self.action_key], td.shape)
        seq_obs, seq_act = obs, act
        if self._carry is not None and self._carry[0].shape[0] == obs.shape[0]:
            seq_obs, seq_act = torch.cat([self._carry[0], obs], 1), torch.cat([self._carry[1], act], 1)
        else:
            lag = self.window - 1
            seq_obs = torch.cat([obs.new_zeros(obs.shape[0], lag, obs.shape[-1]), obs], 1)
            seq_act = torch.cat([act.new_zeros(act.shape[0], lag, act.shape[-1]), act], 1)
        full = td["next", "step_count"].reshape(td.shape) >= self.window
        features = obs.new_zeros(*td.shape, self.target_features.shape[-1])
        if full.any():
            windows = lambda seq: seq.unfold(1, self.window, 1).movedim(-1, 2)[full]  # noqa: E731 [N, L, D]
            features[full] = self.window_features(windows(seq_obs), windows(seq_act)).to(features)
            for _ in range(self.updates_per_batch):
                self.update(features[full])
            self.remember(features[full])
        super().score_batch(batch)  # ẑ for the logs, D's reward (its carry of the last L - 1 steps too)
        batch["next"].set(FEATURES_KEY, features.reshape(*batch.shape, -1))
        batch["next"].set(FULL_KEY, full.reshape(*batch.shape, 1))
        return batch

    @torch.no_grad()
    def relabel(self, sample: TensorDictBase) -> None:
        """A sampled minibatch paid by the current D (DAC): 0 where the window was not yet full."""
        nxt = sample["next"]
        reward = self.reward_of(nxt[FEATURES_KEY]).unsqueeze(-1)
        nxt["style_reward"] = torch.where(nxt[FULL_KEY], reward, torch.zeros_like(reward))

    @torch.no_grad()
    def relabel_sequence(self, obs, act, done, chunk: int = 4096):
        """The base's replayed transitions: D first learns their windows apart from the target's (`warmup_updates`
        steps), then each is paid by it; their features are kept by `sequence_features` for the buffer."""
        features, full = self.sequence_features(obs, act, done, chunk)
        for _ in range(self.warmup_updates):
            self.update(features[full])
        self.remember(features[full])
        reward = torch.where(full, self.reward_of(features), torch.zeros(len(features)))
        return reward.unsqueeze(-1), None

    @torch.no_grad()
    def sequence_features(self, obs: Tensor, act: Tensor, done: Tensor, chunk: int = 4096) -> tuple[Tensor, Tensor]:
        """The standardised features [T, F] of the window ending at each step of a single-env sequence, and [T] whether
        that window is full (zeros where not)."""
        from styleshot.reward.transform import episode_starts

        obs, act = obs.to(torch.float32), act.to(torch.float32)
        done = done.reshape(-1).bool()
        index = torch.arange(len(done))
        first = torch.cummax(torch.where(episode_starts(done), index, torch.zeros_like(index)), 0).values
        full = index - first + 1 >= self.window
        features = obs.new_zeros(len(done), self.target_features.shape[-1])
        offsets = torch.arange(-self.window + 1, 1)
        for part in torch.nonzero(full).flatten().split(chunk):
            rows = part[:, None] + offsets
            features[part] = self.window_features(obs[rows], act[rows]).to(features)
        return features, full

    def training_state(self) -> dict:
        """D, its optimiser, the replay and the sampling stream: what a resumed fine-tune continues."""
        return {"discriminator": self.discriminator.state_dict(), "optimizer": self.optimizer.state_dict(),
                "replay": self.replay[:self.replay_len].clone(), "replay_next": self.replay_next,
                "generator": self.generator.get_state()}

    def load_training_state(self, state: dict) -> None:
        self.discriminator.load_state_dict(state["discriminator"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.replay_len = len(state["replay"])
        self.replay[:self.replay_len] = state["replay"]
        self.replay_next = int(state["replay_next"])
        self.generator.set_state(state["generator"])

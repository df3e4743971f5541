"""CleanRL's sac_continuous_action networks and SAC update in plain PyTorch: the `sac_update` baseline."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


def cleanrl_sample(loc: torch.Tensor, scale: torch.Tensor, low: torch.Tensor, high: torch.Tensor) -> torch.Tensor:
    """CleanRL's action draw: `Normal.rsample` → tanh → rescaled into the action bounds."""
    y = torch.tanh(torch.distributions.Normal(loc, scale).rsample())
    return y * (high - low) / 2.0 + (high + low) / 2.0


class CleanRLSoftQ(nn.Module):
    def __init__(self, obs_dim, act_dim, hidden):
        super().__init__()
        self.fc1, self.fc2, self.fc3 = nn.Linear(obs_dim + act_dim, hidden), nn.Linear(hidden, hidden), nn.Linear(hidden, 1)

    def forward(self, x, a):
        x = F.relu(self.fc1(torch.cat([x, a], 1)))
        return self.fc3(F.relu(self.fc2(x)))


class CleanRLActor(nn.Module):
    """CleanRL's sac_continuous_action actor, with the same tanh-Gaussian as styleshot's."""

    def __init__(self, obs_dim, act_dim, hidden, low, high):
        super().__init__()
        self.fc1, self.fc2 = nn.Linear(obs_dim, hidden), nn.Linear(hidden, hidden)
        self.fc_mean, self.fc_logstd = nn.Linear(hidden, act_dim), nn.Linear(hidden, act_dim)
        self.register_buffer("scale", (high - low) / 2.0)
        self.register_buffer("bias", (high + low) / 2.0)

    def get_action(self, x):
        x = F.relu(self.fc2(F.relu(self.fc1(x))))
        mean, log_std = self.fc_mean(x), torch.tanh(self.fc_logstd(x))
        log_std = -5 + 0.5 * (2 - (-5)) * (log_std + 1)
        normal = torch.distributions.Normal(mean, log_std.exp())
        x_t = normal.rsample()
        y_t = torch.tanh(x_t)
        log_prob = normal.log_prob(x_t) - torch.log(self.scale * (1 - y_t.pow(2)) + 1e-6)
        return y_t * self.scale + self.bias, log_prob.sum(1, keepdim=True)


def cleanrl_sac(obs_dim, act_dim, hidden, low, high, q_lr, policy_lr, alpha_lr, gamma=0.99, tau=0.005):
    """A plain-PyTorch SAC update in CleanRL's form (critic, actor and alpha every step)."""
    actor = CleanRLActor(obs_dim, act_dim, hidden, low, high)
    qf1, qf2 = CleanRLSoftQ(obs_dim, act_dim, hidden), CleanRLSoftQ(obs_dim, act_dim, hidden)
    qf1_t, qf2_t = CleanRLSoftQ(obs_dim, act_dim, hidden), CleanRLSoftQ(obs_dim, act_dim, hidden)
    qf1_t.load_state_dict(qf1.state_dict())
    qf2_t.load_state_dict(qf2.state_dict())
    q_opt = torch.optim.Adam(list(qf1.parameters()) + list(qf2.parameters()), lr=q_lr)
    a_opt = torch.optim.Adam(actor.parameters(), lr=policy_lr)
    target_entropy = -float(act_dim)
    log_alpha = torch.zeros(1, requires_grad=True)
    alpha_opt = torch.optim.Adam([log_alpha], lr=alpha_lr)

    def update(obs, act, rew, next_obs, done):
        alpha = log_alpha.exp().item()
        with torch.no_grad():
            next_a, next_logp = actor.get_action(next_obs)
            min_next = torch.min(qf1_t(next_obs, next_a), qf2_t(next_obs, next_a)) - alpha * next_logp
            target = rew + (1 - done) * gamma * min_next
        qf_loss = F.mse_loss(qf1(obs, act), target) + F.mse_loss(qf2(obs, act), target)
        q_opt.zero_grad()
        qf_loss.backward()
        q_opt.step()
        pi, logp = actor.get_action(obs)
        actor_loss = (alpha * logp - torch.min(qf1(obs, pi), qf2(obs, pi))).mean()
        a_opt.zero_grad()
        actor_loss.backward()
        a_opt.step()
        with torch.no_grad():
            _, logp = actor.get_action(obs)
        alpha_loss = (-log_alpha.exp() * (logp + target_entropy)).mean()
        alpha_opt.zero_grad()
        alpha_loss.backward()
        alpha_opt.step()
        with torch.no_grad():
            for net, tgt in ((qf1, qf1_t), (qf2, qf2_t)):
                for p, tp in zip(net.parameters(), tgt.parameters()):
                    tp.data.copy_(tau * p.data + (1 - tau) * tp.data)

    return update

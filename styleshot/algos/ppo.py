"""PPO from TorchRL parts: `Collector`, `GAE`, `ClipPPOLoss`; one explicit loop.

Every part is a `_target_` node of `conf/algo/ppo.yaml`, built with `hydra.utils.instantiate`.
"""

from __future__ import annotations

import time
from pathlib import Path

import torch
from hydra.utils import instantiate
from torch import nn
from torchrl.modules import MLP, ProbabilisticActor, ValueOperator

from styleshot import StyleshotError
from styleshot.algos.checkpoint import atomic_torch_save, policy_state, rng_state, saved_policy, set_rng_state
from styleshot.algos.common import (KeptWeights, episode_metrics, eval_episodes, evaluate_policy, finish_training,
                                    load_actor_weights, load_init_state, make_tanh_gaussian_actor, progress_bar)
from styleshot.envs import max_episode_steps
from styleshot.interrupts import interrupts_held


ACTIVATIONS = {"tanh": nn.Tanh, "relu": nn.ReLU}


def make_ppo_actor(obs_dim: int, action_spec, hidden_sizes, obs_key: str = "observation",
                   activation: str = "tanh") -> ProbabilisticActor:
    """Tanh-squashed Gaussian policy that records its log-probability for the PPO ratio (`relu`: the
    SAC actor's layers, for a PPO fine-tune of a SAC base)."""
    return make_tanh_gaussian_actor(obs_dim, action_spec, hidden_sizes, activation=ACTIVATIONS[activation],
                                    return_log_prob=True, obs_key=obs_key)


def make_value(obs_dim: int, hidden_sizes, obs_key: str = "observation", activation: str = "tanh") -> ValueOperator:
    net = MLP(in_features=obs_dim, out_features=1, num_cells=list(hidden_sizes), activation_class=ACTIVATIONS[activation])
    return ValueOperator(net, in_keys=[obs_key])


def make_ppo(algo_cfg, env, obs_key: str = "observation"):
    """Actor, critic, `ClipPPOLoss`, `GAE` and optimiser for `env`; the networks read `obs_key`."""
    obs_dim = env.observation_spec[obs_key].shape[-1]
    action_spec = env.action_spec_unbatched if hasattr(env, "action_spec_unbatched") else env.action_spec
    actor = make_ppo_actor(obs_dim, action_spec, algo_cfg.hidden_sizes, obs_key, algo_cfg.activation)
    critic = make_value(obs_dim, algo_cfg.hidden_sizes, obs_key, algo_cfg.activation)
    loss = instantiate(algo_cfg.loss)(actor_network=actor, critic_network=critic)
    advantage = instantiate(algo_cfg.value_estimator)(value_network=critic)
    optim = instantiate(algo_cfg.optim)(loss.parameters())
    return actor, critic, loss, advantage, optim


def team_group(env) -> str | None:
    """The agent group of a multi-agent env (its action key is (group, "action")); None for one agent."""
    key = env.action_key
    return key[0] if isinstance(key, tuple) else None


def make_team_actor(obs_dim: int, n_actions: int, n_agents: int, group: str, hidden_sizes, share_params: bool,
                    action_spec) -> ProbabilisticActor:
    """A categorical policy for every agent of `group`: one `MultiAgentMLP`, shared or per agent."""
    from tensordict.nn import TensorDictModule
    from torch.distributions import Categorical
    from torchrl.modules import MultiAgentMLP

    net = MultiAgentMLP(n_agent_inputs=obs_dim, n_agent_outputs=n_actions, n_agents=n_agents, centralised=False,
                        share_params=share_params, num_cells=list(hidden_sizes), activation_class=nn.Tanh)
    policy = TensorDictModule(net, in_keys=[(group, "observation")], out_keys=[(group, "logits")])
    return ProbabilisticActor(policy, spec=action_spec, in_keys=[(group, "logits")], out_keys=[(group, "action")],
                              distribution_class=Categorical, return_log_prob=True,
                              log_prob_key=(group, "sample_log_prob"))


def load_team_actor(policy_path, env):
    """The team policy saved by a multi-agent PPO run, for the TorchRL env `env`."""
    state = saved_policy(policy_path, "ppo")
    group = team_group(env)
    if group is None or not isinstance(state["obs_key"], tuple):
        raise StyleshotError(f"'{policy_path}' is not a team policy for this multi-agent env.")
    actor = make_team_actor(state["obs_dim"], state["act_dim"], len(env.group_map[group]), group,
                            state["hidden_sizes"], state["share_params"], env.full_action_spec_unbatched)
    actor.load_state_dict(state["actor"])
    return actor


def train_only_agent(params, agent: int, n_agents: int) -> None:
    """Freeze every agent of a per-agent team actor but `agent` (`params`: the actor, or a loss's
    `actor_network_params`): their gradients are zeroed, so the optimiser leaves them as they are
    (the frozen partner of a style fine-tune)."""
    mask = torch.zeros(n_agents)
    mask[agent] = 1.0
    for p in params.parameters():
        if p.ndim >= 2 and p.shape[0] == n_agents:
            p.register_hook(lambda g, m=mask: g * m.reshape(-1, *([1] * (g.ndim - 1))))


def make_team_ppo(algo_cfg, env, group: str):
    """The multi-agent branch of `make_ppo` (MAPPO/IPPO): a categorical policy and a critic, each a
    `MultiAgentMLP` over the agents of `group`, shared or per agent (`algo.share_params`); the critic
    sees every agent's observation when `algo.centralised_critic`."""
    from torchrl.modules import MultiAgentMLP

    n_agents = len(env.group_map[group])
    obs_dim = env.observation_spec[group, "observation"].shape[-1]
    n_actions = env.full_action_spec[group, "action"].space.n
    actor = make_team_actor(obs_dim, n_actions, n_agents, group, algo_cfg.hidden_sizes, algo_cfg.share_params,
                            env.full_action_spec_unbatched)
    critic_net = MultiAgentMLP(n_agent_inputs=obs_dim, n_agent_outputs=1, n_agents=n_agents,
                               centralised=algo_cfg.centralised_critic, share_params=algo_cfg.share_params,
                               num_cells=list(algo_cfg.hidden_sizes), activation_class=nn.Tanh)
    critic = ValueOperator(critic_net, in_keys=[(group, "observation")], out_keys=[(group, "state_value")])
    keys = {"reward": (group, "reward"), "done": (group, "done"), "terminated": (group, "terminated"),
            "value": (group, "state_value"), "advantage": (group, "advantage"), "value_target": (group, "value_target")}
    loss = instantiate(algo_cfg.loss)(actor_network=actor, critic_network=critic)
    loss.set_keys(action=(group, "action"), sample_log_prob=(group, "sample_log_prob"), **keys)
    advantage = instantiate(algo_cfg.value_estimator)(value_network=critic)
    advantage.set_keys(**keys)
    optim = instantiate(algo_cfg.optim)(loss.parameters())
    return actor, critic, loss, advantage, optim


def ppo_losses(loss_td) -> torch.Tensor:
    return sum(v for k, v in loss_td.items() if k.startswith("loss_"))


def train_ppo(cfg, env, eval_env, tracker, out_dir: Path, resume_state: dict | None = None,
              init_state: dict | None = None, style=None) -> dict:
    """The PPO loop: collect a batch, GAE, `epochs` passes of shuffled minibatches, log, checkpoint.

    `style` (a `styleshot.reward.training.StyleTraining`) fine-tunes on the style reward: each collected batch
    is mixed with its weight (Eq. 3) before GAE reads it.

    `resume_state` continues a checkpoint; `init_state` warm-starts actor and critic from one (from a
    SAC base's checkpoint the actor alone: the critic starts fresh, and the batches of the first
    `algo.critic_warmup_frames` frames train it alone, so the actor first follows a fitted value).

    A style fine-tune with a `style.selector` (finetune.probe.keep_best) keeps its best periodic weights, the
    last weights included, as SAC's does: the return floor of an on-policy fine-tune.
    """
    algo = cfg.algo
    # A style fine-tune grades its own rollouts afterwards (eval/*); the loop's evaluations are its
    # deterministic view.
    eval_prefix = "eval" if style is None else "eval/deterministic"
    obs_key = style.obs_key if style is not None else "observation"
    team = team_group(env)  # a multi-agent env's group of agents (Overcooked), or None
    if team is None:
        actor, critic, loss, advantage, optim = make_ppo(algo, env, obs_key)
    else:
        from styleshot.envs.overcooked import set_shaping_factor, team_task_metrics

        actor, critic, loss, advantage, optim = make_team_ppo(algo, env, team)
        obs_key = (team, "observation")
        set_shaping_factor(eval_env, 0.0)  # eval/return is the team's delivery reward alone
    frames, batches = 0, 0
    selector = style.selector if style is not None else None  # keep_best: the best weights over a return floor
    kept = KeptWeights(resume_state.get("best") if resume_state is not None else None)
    if init_state is not None and init_state["algo"] != "ppo":
        load_actor_weights(loss, init_state)
    elif init_state is not None:
        load_init_state(loss, init_state, env, obs_key)
    if team is not None and style is not None:  # a style fine-tune trains the scored player alone
        train_only_agent(loss.actor_network_params, style.transform.agent, len(env.group_map[team]))
    if resume_state is not None:
        loss.load_state_dict(resume_state["loss"])
        optim.load_state_dict(resume_state["optim"])
        frames, batches = resume_state["frames"], resume_state["batches"]
        set_rng_state(resume_state)
        if style is not None and resume_state.get("style") is not None:
            style.load_state_dict(resume_state["style"])
    if selector is not None and resume_state is None:  # the starting weights are a candidate: none better, they are kept
        tracker.log_metrics(kept.select(selector, actor, frames, loss), step=frames)
    obs_dim = env.observation_spec[obs_key].shape[-1]
    act_dim = actor.spec["action"].shape[-1] if team is None else env.full_action_spec[team, "action"].space.n
    ckpt_path = out_dir / "checkpoint.pt"
    base_lr = [g["lr"] for g in optim.param_groups]
    total_batches = max(1, -(-algo.total_frames // algo.frames_per_batch))

    def save_checkpoint():
        atomic_torch_save({
            "kind": "train_state", "algo": "ppo", "styled": style is not None, "frames": frames, "batches": batches,
            "loss": loss.state_dict(), "optim": optim.state_dict(), **rng_state(),
            "style": style.state_dict() if style is not None else None,
            "run_id": tracker.run_id, "policy": policy_state(actor, algo, obs_dim, act_dim), "best": kept.state,
        }, ckpt_path)

    eval_every = cfg.profile.eval_every_frames
    next_eval = (frames // eval_every + 1) * eval_every if eval_every else None
    metrics: dict = {}
    remaining = algo.total_frames - frames
    if remaining > 0:
        collector = instantiate(algo.collector, total_frames=remaining)(create_env_fn=env, policy=actor)
        bar = progress_bar(algo.total_frames, frames, cfg.profile.progress, "ppo")
        start, start_frames = time.perf_counter(), frames
        for batch in collector:
            frames += batch.numel()
            batches += 1
            metrics = episode_metrics(batch, group=team)
            if team is not None:
                metrics.update(team_task_metrics(batch, max_episode_steps(cfg.env)))
            if team is not None and algo.shaping_anneal_frames:  # shaped rewards fade out; this factor holds from now on
                factor = cfg.env.shaping_factor * max(0.0, 1.0 - frames / algo.shaping_anneal_frames)
                set_shaping_factor(env, factor)
                metrics["train/shaping_factor"] = factor
            if style is not None:  # Eq. 3: R = R_env + s_w · R_style, on the scored agent's reward
                weight, style_metrics = style.start_iteration(batches, batch)
                metrics.update(style_metrics)
                reward = batch[style.reward_key]
                mixed = style.mix(batch["next", "env_reward"], batch["next", "style_reward"], weight)
                if style.agent is None:
                    reward = mixed
                else:
                    reward = reward.clone()
                    reward.select(batch.ndim, style.agent).copy_(mixed)
                batch[style.reward_key] = reward
            if algo.anneal_lr:
                frac = max(0.0, 1.0 - (batches - 1) / total_batches)
                for group, lr in zip(optim.param_groups, base_lr):
                    group["lr"] = lr * frac
            with torch.no_grad(), interrupts_held():
                advantage(batch)
            data = batch.reshape(-1)
            logs = []
            critic_only = frames <= algo.critic_warmup_frames
            for _ in range(algo.epochs):
                for idx in torch.randperm(data.numel()).split(algo.minibatch_size):
                    with interrupts_held():  # Ctrl-C and SIGTERM wait for the step's end
                        loss_td = loss(data[idx])
                        optim.zero_grad(set_to_none=True)
                        (loss_td["loss_critic"] if critic_only else ppo_losses(loss_td)).backward()
                        if algo.max_grad_norm is not None:
                            torch.nn.utils.clip_grad_norm_(loss.parameters(), algo.max_grad_norm)
                        optim.step()
                    logs.append(loss_td.detach().select(*[k for k in loss_td.keys() if k.startswith("loss_")]))
            mean = torch.stack(logs).mean()
            metrics.update({f"train/{k}": mean[k].item() for k in mean.keys()})
            metrics["train/lr"] = optim.param_groups[0]["lr"]
            collector.update_policy_weights_()
            metrics["train/fps"] = (frames - start_frames) / (time.perf_counter() - start)
            if next_eval is not None and frames >= next_eval and frames < algo.total_frames:
                metrics.update(evaluate_policy(actor, eval_env, eval_episodes(cfg), max_episode_steps(cfg.env),
                                               eval_prefix, team))
                if selector is not None:
                    metrics.update(kept.select(selector, actor, frames, loss))
                next_eval += eval_every
            tracker.log_metrics(metrics, step=frames)
            bar.update(batch.numel())
            if batches % cfg.profile.checkpoint_every_batches == 0:
                save_checkpoint()
                tracker.log_checkpoint(ckpt_path)  # a resumable run: the state to resume from, then its metrics
        bar.close()
        collector.shutdown()
    if selector is not None:  # the last weights are the final candidate
        last = kept.select(selector, actor, frames, loss)
        choice = last | selector.kept_metrics(last, kept.restore(loss))
        tracker.log_metrics(choice, step=frames)
        metrics = metrics | choice
    save_checkpoint()
    return finish_training(cfg, actor, eval_env, tracker, frames, metrics, out_dir, obs_dim, act_dim, eval_prefix, team,
                           evaluate=style is None)

"""SAC from TorchRL parts: `Collector`, a replay buffer, `SACLoss` + `SoftUpdate`; one explicit loop.

Every part is a `_target_` node of `conf/algo/sac.yaml`, built with `hydra.utils.instantiate`.
"""

from __future__ import annotations

import time
from pathlib import Path

import torch
from hydra.utils import instantiate
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.modules import MLP, ProbabilisticActor, ValueOperator
from torchrl.objectives import ValueEstimators

from styleshot.algos.checkpoint import actor_obs_key, atomic_torch_save, policy_state, rng_state, set_rng_state
from styleshot.algos.common import (KeptWeights, action_sampler, episode_metrics, evaluate_policy, finish_training,
                                    load_init_state, make_tanh_gaussian_actor, progress_bar, regime_noise)
from styleshot.algos.trust import StartTrustRegion
from styleshot.envs import max_episode_steps
from styleshot.interrupts import interrupts_held

# Keys the SAC loss reads; everything else a batch carries stays out of the replay buffer.
BUFFER_KEYS = ["observation", "action", ("next", "observation"), ("next", "reward"),
               ("next", "done"), ("next", "terminated")]


def buffer_keys(obs_key: str = "observation") -> list:
    """BUFFER_KEYS with the networks' observation key (`observation_style` with observe_style)."""
    return BUFFER_KEYS if obs_key == "observation" else BUFFER_KEYS + [obs_key, ("next", obs_key)]


def n_step_transitions(batch: TensorDict, n_steps: int, gamma: float, reward_keys) -> TensorDict:
    """`batch` (consecutive steps along its last dim) as n-step transitions, for an n-step TD target.

    Step t's rewards become the discounted sums over its next k = min(n, steps to its episode's end,
    steps to the batch's end) steps, its `next` entries (observation, done, terminated) those of step
    t + k - 1, and `steps_to_next_obs` = k, which TorchRL's TD(0) estimator reads to bootstrap with
    gamma^k. A batch boundary only shortens the sum, so no step waits for the next batch. Each reward
    key is summed on its own (the fine-tune mixes env and style rewards per minibatch)."""
    if n_steps == 1:
        return batch
    T = batch.shape[-1]
    done = batch["next", "done"].squeeze(-1)
    rewards = {key: batch["next", key] for key in reward_keys}
    sums = {key: r.clone() for key, r in rewards.items()}
    steps = torch.ones_like(done, dtype=torch.long)
    running = ~done  # step t's sum goes on past step t + i - 1
    for i in range(1, min(n_steps, T)):
        valid = torch.zeros_like(done)
        valid[..., :T - i] = running[..., :T - i]
        for key, r in rewards.items():
            sums[key][..., :T - i, :] += (gamma ** i) * r[..., i:, :] * valid[..., :T - i, None]
        steps += valid
        running = torch.zeros_like(done)
        running[..., :T - i] = valid[..., :T - i] & ~done[..., i:]
    out = batch.clone(False)
    last = torch.arange(T).expand_as(steps) + steps - 1
    out.set("next", batch["next"].exclude(*reward_keys).gather(-1, last).update(
        {key: sums[key] for key in reward_keys}), inplace=False)
    out.set("steps_to_next_obs", steps.unsqueeze(-1))
    return out


def make_sac_actor(obs_dim: int, action_spec, hidden_sizes, obs_key: str = "observation") -> ProbabilisticActor:
    """Gaussian policy squashed by tanh into the action bounds."""
    return make_tanh_gaussian_actor(obs_dim, action_spec, hidden_sizes, activation=nn.ReLU, obs_key=obs_key)


def make_collection_policy(actor: ProbabilisticActor, noise: float | None = None) -> TensorDictModule:
    """The exploration policy the collector runs: `actor`'s network, sampled directly; with `noise`, its
    mode plus that much Gaussian noise (a styled loop under `env.action_regime=mode_noise`)."""
    key = actor_obs_key(actor)
    return TensorDictModule(action_sampler(actor, noise=noise, obs_key=key), in_keys=[key], out_keys=["action"])


def make_qvalue(obs_dim: int, act_dim: int, hidden_sizes, obs_key: str = "observation",
                layer_norm: bool = False) -> ValueOperator:
    """A Q critic on (observation, action); `layer_norm`: a LayerNorm after each hidden layer."""
    norm = {"norm_class": nn.LayerNorm, "norm_kwargs": [{"normalized_shape": n} for n in hidden_sizes]} if layer_norm else {}
    net = MLP(in_features=obs_dim + act_dim, out_features=1, num_cells=list(hidden_sizes), activation_class=nn.ReLU, **norm)
    return ValueOperator(net, in_keys=[obs_key, "action"])


def make_sac_loss(algo_cfg, actor, qvalue, action_spec):
    """`SACLoss` (from `algo.loss`) with a TD(0) estimator and its `SoftUpdate` target updater."""
    loss = instantiate(algo_cfg.loss)(actor_network=actor, qvalue_network=qvalue, action_spec=action_spec)
    loss.make_value_estimator(ValueEstimators.TD0, gamma=algo_cfg.gamma)
    target_updater = instantiate(algo_cfg.target_update)(loss)
    return loss, target_updater


def make_sac_optimizer(loss, optimizer, actor_lr: float, critic_lr: float, alpha_lr: float):
    """One optimiser (`optimizer`, e.g. a partial `torch.optim.Adam`) with a parameter group per
    network, each at its own learning rate: the actor, the Q critics and the temperature log α
    (the published Hopper settings use critic and α rates above the actor's)."""
    groups = [{"params": list(loss.actor_network_params.values(True, True)), "lr": actor_lr, "name": "actor"},
              {"params": list(loss.qvalue_network_params.values(True, True)), "lr": critic_lr, "name": "critic"}]
    if not loss.fixed_alpha:  # `algo.loss.fixed_alpha=true`: log α is a buffer, not a parameter
        groups.append({"params": [loss.log_alpha], "lr": alpha_lr, "name": "alpha"})
    return optimizer(groups)


def make_sac(algo_cfg, env, obs_key: str = "observation"):
    """Actor, loss, target updater, optimiser and replay buffer for `env`; the networks read `obs_key`."""
    obs_dim = env.observation_spec[obs_key].shape[-1]
    action_spec = env.action_spec_unbatched if hasattr(env, "action_spec_unbatched") else env.action_spec
    actor = make_sac_actor(obs_dim, action_spec, algo_cfg.hidden_sizes, obs_key)
    qvalue = make_qvalue(obs_dim, action_spec.shape[-1], algo_cfg.hidden_sizes, obs_key,
                         layer_norm=algo_cfg.get("critic_layer_norm", False))
    with torch.no_grad():  # fail here, not mid-training, if the actor does not fit the env's specs
        actor(env.fake_tensordict().reshape(-1)[:1].clone())
    loss, target_updater = make_sac_loss(algo_cfg, actor, qvalue, action_spec)
    optim = instantiate(algo_cfg.optim)(loss)
    buffer = instantiate(algo_cfg.replay_buffer)
    return actor, loss, target_updater, optim, buffer


def sac_update(loss, optim, target_updater, sample, max_grad_norm=None, critic_only: bool = False,
               anchor=None, trust=None) -> TensorDict:
    """One gradient step on actor, critics and temperature (one summed backward; SACLoss detaches);
    `critic_only`: the critics alone (the actor and α get no gradient, so Adam leaves them). `anchor` (a
    `styleshot.algos.anchor.TargetAnchor`, finetune/method=anchored): the actor's loss is its RL term scaled
    plus the target's BC term. `trust` (a `styleshot.algos.trust.StartTrustRegion`, finetune.start_kl): plus the
    KL to the starting actor. Ctrl-C and SIGTERM wait for the step's end (`interrupts_held`)."""
    with interrupts_held():
        loss_td = loss(sample)
        actor_loss = rl_term = loss_td["loss_actor"]
        if anchor is not None and not critic_only:
            scale, bc = anchor.actor_terms(loss)
            rl_term = scale * rl_term
            actor_loss = rl_term + bc
        if trust is not None and not critic_only:
            actor_loss = actor_loss + trust.actor_term(loss, sample, rl_term)
        total = loss_td["loss_qvalue"] if critic_only else actor_loss + loss_td["loss_qvalue"] + loss_td["loss_alpha"]
        optim.zero_grad(set_to_none=True)
        total.backward()
        if max_grad_norm is not None:
            torch.nn.utils.clip_grad_norm_(loss.parameters(), max_grad_norm)
        optim.step()
        target_updater.step()
    return loss_td.detach()


def update_starts(algo) -> tuple[int, int]:
    """The frames at which SAC's first update runs (random and learning-start frames collected) and at
    which the actor's first update runs (the critic warm-up done after it)."""
    learning_starts = max(int(algo.init_random_frames), int(algo.learning_starts))
    return learning_starts, learning_starts + int(algo.critic_warmup_frames)


def train_sac(cfg, env, eval_env, tracker, out_dir: Path, resume_state: dict | None = None,
              init_state: dict | None = None, style=None, init_buffer: TensorDict | None = None) -> dict:
    """The SAC loop: collect a batch, extend the buffer, `utd_ratio` updates per frame, log, checkpoint.

    `algo.n_steps` > 1 stores n-step transitions (`n_step_transitions`): the critic's target sums the
    next n rewards, so a reward that arrives late (a window's style) reaches the action sooner.

    Updates start once `init_random_frames` (random actions) and `learning_starts` (the current,
    e.g. warm-started, policy's own actions) frames are collected; the updates of the next
    `critic_warmup_frames` frames train the critics only, so a warm start's actor first follows a
    critic that has seen the new reward (the experts and fine-tune stages set both).

    `resume_state` continues a checkpoint (weights, optimiser, buffer, counters); `init_state`
    warm-starts from one (actor, critics, targets and α only: a fresh optimiser and buffer).
    `style` (a `styleshot.reward.training.StyleTraining`) fine-tunes on the style reward: the buffer keeps
    `env_reward` and `style_reward` unweighted, and every sampled minibatch is mixed with the current
    weight (Eq. 3), so stale weights never enter the target. `init_buffer` (transitions with every
    key the buffer keeps, e.g. the base's relabeled by `stages.finetune_setup.base_replay`) fills the buffer
    before the first frame; a resumed run's buffer already holds them.

    `algo.keep_best` (not for a style fine-tune): the weights of the best periodic evaluation, the
    last weights included, are loaded at the end, evaluated on fresh episodes and saved. A style
    fine-tune keeps its best weights only with a `style.selector` (finetune.probe.keep_best), which scores
    each periodic evaluation (the last weights included) on its own episodes.
    """
    algo = cfg.algo
    # A style fine-tune grades its own rollouts afterwards (eval/*); the loop's evaluations are its
    # deterministic view.
    eval_prefix = "eval" if style is None else "eval/deterministic"
    obs_key = style.obs_key if style is not None else "observation"
    actor, loss, target_updater, optim, buffer = make_sac(algo, env, obs_key)
    keys = buffer_keys(obs_key)
    reward_keys = ["reward"]
    if style is not None:
        keys = keys + [("next", "env_reward"), ("next", "style_reward")] + style.buffer_keys
        reward_keys += ["env_reward", "style_reward"]
    if algo.n_steps > 1:
        keys = keys + ["steps_to_next_obs"]
    frames, batches, weight = 0, 0, 0.0
    selector = style.selector if style is not None else None
    anchor = style.anchor if style is not None else None  # finetune/method=anchored: the target's pairs in the actor's loss
    keep_best = bool(algo.keep_best) if style is None else selector is not None
    if init_state is not None:
        load_init_state(loss, init_state, env, obs_key)
    start_kl = cfg.finetune.get("start_kl", 0.0) if style is not None else 0.0
    trust = StartTrustRegion(actor, start_kl) if start_kl else None  # finetune.start_kl: near the starting actor
    if resume_state is not None:
        loss.load_state_dict(resume_state["loss"])
        optim.load_state_dict(resume_state["optim"])
        if resume_state["buffer"]:
            buffer.extend(TensorDict(resume_state["buffer"], batch_size=[resume_state["buffer_len"]]))
        frames, batches = resume_state["frames"], resume_state["batches"]
        set_rng_state(resume_state)
        if style is not None and resume_state.get("style") is not None:
            style.load_state_dict(resume_state["style"])
        if trust is not None:
            trust.load_state_dict(resume_state["trust"])
    elif init_buffer is not None:
        buffer.extend(init_buffer.select(*keys))
    kept = KeptWeights(resume_state.get("best") if resume_state is not None else None)  # with keep_best
    if selector is not None and resume_state is None:  # the starting weights are a candidate: none better, they are kept
        tracker.log_metrics(kept.select(selector, actor, frames, loss), step=frames)

    obs_dim = env.observation_spec[obs_key].shape[-1]
    act_dim = actor.spec["action"].shape[-1]
    ckpt_path = out_dir / "checkpoint.pt"

    def save_checkpoint():
        # Raw (`buffer[...]` would apply transforms) and cloned: torch.save writes a view's whole storage,
        # so the slice alone would write the buffer's full preallocated capacity (algo.buffer_size rows).
        data = buffer.storage[:len(buffer)].clone() if len(buffer) else None
        atomic_torch_save({
            "kind": "train_state", "algo": "sac", "styled": style is not None, "frames": frames, "batches": batches,
            "loss": loss.state_dict(), "optim": optim.state_dict(), **rng_state(),
            "style": style.state_dict() if style is not None else None,
            "buffer": data.to_dict() if data is not None else {}, "buffer_len": len(buffer),
            "run_id": tracker.run_id, "policy": policy_state(actor, algo, obs_dim, act_dim), "best": kept.state,
            "trust": trust.state_dict() if trust is not None else None,
        }, ckpt_path)

    def evaluate() -> dict:
        """A periodic evaluation: the mode's return; with a selector, its own scores too."""
        evaluation = evaluate_policy(actor, eval_env, cfg.profile.eval_episodes, max_episode_steps(cfg.env), eval_prefix)
        return evaluation | (selector.evaluate(actor) if selector is not None else {})

    def consider(evaluation: dict) -> None:
        """Keep the current weights if this evaluation scores best yet (its mean return; a selector's score)."""
        if keep_best:
            kept.consider(evaluation[f"{eval_prefix}/return"] if selector is None else selector.score(evaluation), frames, loss)

    def restore_best() -> dict:
        """The last weights are the final candidate; load the best weights for the fresh final evaluation
        (and the checkpoint a warm start reads); log which they were, and return that."""
        last = evaluate()
        consider(last)
        kept_frames = kept.restore(loss)
        if selector is not None:
            choice = {k: v for k, v in last.items() if k.startswith("select/")} | selector.kept_metrics(last, kept_frames)
        else:
            choice = {f"{eval_prefix}/last_return": last[f"{eval_prefix}/return"], f"{eval_prefix}/kept_frames": kept_frames,
                      f"{eval_prefix}/kept_selection_return": kept.state["score"]}
        tracker.log_metrics(choice, step=frames)
        return choice

    learning_starts, actor_starts = update_starts(algo)
    remaining = algo.total_frames - frames
    eval_every = cfg.profile.eval_every_frames
    next_eval = (frames // eval_every + 1) * eval_every if eval_every else None
    metrics: dict = {}
    if remaining > 0:
        collector = instantiate(algo.collector, total_frames=remaining,
                                init_random_frames=max(0, algo.init_random_frames - frames))(
            # A styled loop collects in the env's action regime: its reward's windows are read as the dataset was.
            create_env_fn=env, policy=make_collection_policy(actor, regime_noise(cfg.env) if style is not None else None))
        bar = progress_bar(algo.total_frames, frames, cfg.profile.progress, "sac")
        start, start_frames = time.perf_counter(), frames
        for batch in collector:
            batches += 1
            weight, style_metrics = style.start_iteration(batches, batch) if style is not None else (0.0, {})
            buffer.extend(n_step_transitions(batch, algo.n_steps, algo.gamma, reward_keys).select(*keys).reshape(-1))
            batch = batch.reshape(-1)
            frames += batch.numel()
            metrics = episode_metrics(batch) | style_metrics
            if frames >= learning_starts:
                critic_only = algo.critic_warmup_frames > 0 and frames <= actor_starts
                losses = []
                for _ in range(int(batch.numel() * algo.utd_ratio)):
                    sample = buffer.sample()
                    if style is not None:  # Eq. 3: R = R_env + s_w · R_style
                        style.relabel(sample)
                        nxt = sample["next"]
                        nxt["reward"] = style.mix(nxt["env_reward"], nxt["style_reward"], weight)
                    losses.append(sac_update(loss, optim, target_updater, sample, algo.max_grad_norm,
                                             critic_only=critic_only, anchor=anchor, trust=trust))
                if anchor is not None:
                    metrics.update(anchor.metrics())
                if trust is not None:
                    metrics.update(trust.metrics())
                if losses:
                    mean = torch.stack(losses).mean()
                    metrics.update({f"train/{k}": mean[k].item() for k in ("loss_actor", "loss_qvalue", "loss_alpha")})
                    metrics["train/alpha"] = mean["alpha"].item()
                    metrics["train/entropy"] = mean["entropy"].item()
            collector.update_policy_weights_()
            metrics["train/fps"] = (frames - start_frames) / (time.perf_counter() - start)
            if next_eval is not None and frames >= next_eval and frames < algo.total_frames:
                evaluation = evaluate()
                consider(evaluation)
                metrics.update(evaluation)
                next_eval += eval_every
            tracker.log_metrics(metrics, step=frames)
            bar.update(batch.numel())
            bar.set_postfix({k.split("/")[-1]: f"{v:.3g}" for k, v in metrics.items() if "return" in k or k.endswith("qvalue")})
            if batches % cfg.profile.checkpoint_every_batches == 0:
                save_checkpoint()
                tracker.log_checkpoint(ckpt_path)  # a resumable run: the state to resume from, then its metrics
        bar.close()
        collector.shutdown()
    if keep_best:
        metrics = metrics | restore_best()
    save_checkpoint()
    return finish_training(cfg, actor, eval_env, tracker, frames, metrics, out_dir, obs_dim, act_dim, eval_prefix,
                           evaluate=style is None)


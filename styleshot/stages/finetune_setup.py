"""The fine-tune's set-up that the multi-task policy shares: its algo config (`finetune_cfg`) and the base's
replayed transitions (`base_replay`). Here, below both `stages.finetune` and `stages.multitask`, so the
imports run one way (finetune -> multitask -> finetune_setup)."""

from __future__ import annotations

import copy

import torch
from omegaconf import open_dict
from tensordict import TensorDict

from styleshot import StyleshotError
from styleshot.algos.sac import n_step_transitions
from styleshot.config import PPOConfig, group_option, observes, set_learning_rates, set_sac_warm_start
from styleshot.reward.transform import OBSERVATION_STYLE, StyleReward, episode_starts


def base_replay(base_state: dict, frames: int, transform: StyleReward, n_steps: int, gamma: float) -> TensorDict:
    """finetune.base_buffer_frames: the base's last `frames` transitions (collection order, one env),
    from the first episode start among them, relabeled for the fine-tune: `env_reward` the env's reward,
    `style_reward` scored by `transform` on the stored sequence (as collection writes it), as the
    fine-tune's n-step transitions."""
    length = int(base_state.get("buffer_len") or 0)
    if not length:
        raise StyleshotError("finetune.base_buffer_frames replays the base's replay buffer, but the base checkpoint "
                             "holds none: set finetune.base_buffer_frames=0.")
    data = TensorDict(base_state["buffer"], batch_size=[length])
    if frames < length:  # a cut: from the first episode that starts inside it, so every window is whole
        data = data[length - frames:]
        ends = torch.nonzero(data["next", "done"].reshape(-1)).flatten()
        data = data[int(ends[0]) + 1:] if len(ends) else data[:0]
    if not len(data):
        raise StyleshotError(f"finetune.base_buffer_frames={frames} holds no whole episode of the base's buffer: "
                             "raise it.")
    done = data["next", "done"].reshape(-1)
    data.set(("next", "env_reward"), data["next", "reward"].clone())
    style, after = transform.relabel_sequence(data["observation"], data["action"], done)
    data.set(("next", "style_reward"), style)
    if hasattr(transform, "sequence_features"):  # finetune/method=adversarial: what its D pays each sampled step by
        features, full = transform.sequence_features(data["observation"], data["action"], done)
        data.set(("next", "style_features"), features)
        data.set(("next", "style_full"), full.unsqueeze(-1))
    if after is not None:  # reward.observe_*: what the networks read, before and after each step
        before = torch.cat([after.new_zeros(1, after.shape[-1]), after[:-1]])
        before[episode_starts(done)] = 0.0  # a reset observes zeros
        data.set(OBSERVATION_STYLE, torch.cat([data["observation"], before], -1))
        data.set(("next", OBSERVATION_STYLE), torch.cat([data["next", "observation"], after], -1))
    out = n_step_transitions(data, n_steps, gamma, ["reward", "env_reward", "style_reward"])
    if n_steps == 1:  # one-step transitions beside a fine-tune's n-step ones (finetune.probe.base_buffer_n_steps=1)
        out.set("steps_to_next_obs", torch.ones(len(out), 1, dtype=torch.long))
    return out


def finetune_cfg(cfg):
    """`cfg` with the algo budget of `finetune` (its own env count, no random warm-up) and its optional
    learning rate (and `finetune.algo=ppo` on a SAC base: PPO's settings with the base actor's layers); a
    team's fine-tune trains player 0's own weights (`share_params=false`), the partner's stay the base's,
    on the delivery reward alone (the paper's R_env; the shaped rewards only taught the base team)."""
    ft = copy.deepcopy(cfg)
    with open_dict(ft):
        ft.env.num_envs = cfg.finetune.num_envs  # the base's env.num_envs sized its training, not this one
        if cfg.env.name == "overcooked":  # the task reward is the team's deliveries: no shaping to anneal
            ft.algo.share_params = False
            ft.algo.shaping_anneal_frames = None
            ft.env.shaping_factor = 0.0
        if cfg.finetune.algo != cfg.algo.name:  # PPO on the SAC base: the base actor's layers, a fresh critic
            ft.algo = group_option("algo", cfg.finetune.algo, PPOConfig)
            ft.algo.hidden_sizes = list(cfg.algo.hidden_sizes)
            ft.algo.activation = "relu"
            ft.algo.critic_warmup_frames = cfg.finetune.critic_warmup_frames
        ft.algo.total_frames = cfg.finetune.total_frames
        ft.algo.frames_per_batch = cfg.finetune.frames_per_batch
        if ft.algo.name == "sac":  # no random warm-up; the base's own frames, then the critics first
            set_sac_warm_start(ft.algo, cfg.finetune.learning_starts, cfg.finetune.critic_warmup_frames,
                               cfg.finetune.probe.target_entropy, cfg.finetune.probe.n_steps)
            if cfg.finetune.probe.noise_correlation:  # the collection's noise correlated in time
                ft.algo.collector = {"_target_": "styleshot.algos.exploration.correlated_collector", "_partial_": True,
                                     "collector": ft.algo.collector, "correlation": cfg.finetune.probe.noise_correlation}
        if cfg.finetune.lr is not None:
            set_learning_rates(ft.algo.optim, cfg.finetune.lr)
        if cfg.finetune.probe.actor_lr is not None:  # checked: a SAC fine-tune
            ft.algo.optim.actor_lr = cfg.finetune.probe.actor_lr
    return ft


def check_finetune_algo(cfg) -> None:
    """finetune.algo: the base's algorithm, or PPO on the SAC Hopper base."""
    algo = cfg.finetune.algo
    if algo == cfg.algo.name:
        return
    if algo != "ppo" or cfg.algo.name != "sac" or cfg.env.name != "hopper":
        raise StyleshotError(f"finetune.algo must be the base's algorithm (algo={cfg.algo.name}) or, on env=hopper "
                             f"with algo=sac, ppo; got finetune.algo={algo}.")
    if observes(cfg):
        raise StyleshotError("finetune.algo=ppo cannot be combined with reward.observe_style or finetune.probe.observe_features or observe_action: "
                             "the PPO fine-tune starts from the base actor's own inputs.")


def check_base_buffer(cfg) -> None:
    """finetune.base_buffer_frames: a whole number of frames, for a SAC fine-tune of a SAC base (with
    observe_style, the replayed transitions get the running ẑ that collection would have written)."""
    frames = cfg.finetune.base_buffer_frames
    if frames < 0:
        raise StyleshotError(f"finetune.base_buffer_frames must be a whole number of frames, 0 or more (0: an empty "
                             f"buffer), got {frames}.")
    if frames and (cfg.algo.name != "sac" or cfg.finetune.algo != "sac"):
        raise StyleshotError(f"finetune.base_buffer_frames replays a SAC base's replay buffer; a finetune.algo="
                             f"{cfg.finetune.algo} fine-tune of an algo={cfg.algo.name} base has none: set it to 0.")


def check_finetune(cfg) -> None:
    """What `finetune_cfg` applies to a SAC fine-tune: its n-step target, the collection noise's
    correlation and the replayed base transitions (`check_base_buffer`)."""
    steps = {"finetune.probe.n_steps": cfg.finetune.probe.n_steps, "finetune.probe.base_buffer_n_steps": cfg.finetune.probe.base_buffer_n_steps}
    if cfg.algo.name == "sac":
        steps["algo.n_steps"] = cfg.algo.n_steps
    if cfg.finetune.algo != "sac" and cfg.finetune.probe.n_steps is not None:
        raise StyleshotError(f"finetune.probe.n_steps is SAC's n-step TD target; a finetune.algo={cfg.finetune.algo} "
                             "fine-tune has its own value estimator (GAE).")
    if not 0 <= cfg.finetune.probe.noise_correlation < 1:
        raise StyleshotError(f"finetune.probe.noise_correlation is the exploration noise's correlation from one step to the next, "
                             f"from 0 (white) up to but not including 1, got {cfg.finetune.probe.noise_correlation}.")
    if cfg.finetune.probe.noise_correlation and cfg.finetune.algo != "sac":
        raise StyleshotError(f"finetune.probe.noise_correlation correlates SAC's collection noise; a finetune.algo="
                             f"{cfg.finetune.algo} fine-tune samples its own: set finetune.probe.noise_correlation=0.")
    if cfg.finetune.probe.noise_correlation and cfg.env.get("action_regime") == "mode_noise":
        raise StyleshotError("finetune.probe.noise_correlation correlates the policy's own draws, and env.action_regime="
                             "mode_noise collects at the mode plus fixed noise: set one of them back (0, or policy).")
    check_base_buffer(cfg)
    actor_lr = cfg.finetune.probe.get("actor_lr")
    if actor_lr is not None and (cfg.finetune.algo != "sac" or not actor_lr > 0):
        raise StyleshotError(f"finetune.probe.actor_lr is a SAC fine-tune's actor learning rate, a number above 0; got "
                             f"{actor_lr} for a finetune.algo={cfg.finetune.algo} fine-tune (null: finetune.lr).")
    start_kl = cfg.finetune.get("start_kl", 0.0)
    if start_kl < 0 or (start_kl and cfg.finetune.algo != "sac"):
        raise StyleshotError(f"finetune.start_kl is the weight of a SAC fine-tune's KL to its starting actor, 0 or "
                             f"more; got {start_kl} for a finetune.algo={cfg.finetune.algo} fine-tune (PPO's clip is its "
                             "own trust region: 0).")
    for name, n in steps.items():
        if n is not None and n < 1:
            raise StyleshotError(f"{name} must be a whole number of steps, 1 or more (1: TD(0)), got {n}.")
    own_steps = cfg.finetune.probe.n_steps or (cfg.algo.n_steps if cfg.algo.name == "sac" else 1)
    if (cfg.finetune.probe.base_buffer_n_steps or 1) > 1 and own_steps == 1:
        raise StyleshotError(f"finetune.probe.base_buffer_n_steps={cfg.finetune.probe.base_buffer_n_steps} needs the fine-tune's own "
                             "n-step target (finetune.probe.n_steps > 1); at TD(0) the replay is one-step too: leave it null.")

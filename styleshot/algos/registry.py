"""The algorithms by name: each one's training loop and actor builder (`algo=sac|ppo`)."""

from __future__ import annotations

from styleshot.algos.checkpoint import saved_policy
from styleshot.algos.ppo import make_ppo_actor, train_ppo
from styleshot.algos.sac import make_sac_actor, train_sac

TRAINERS = {"sac": train_sac, "ppo": train_ppo}
ACTORS = {"sac": make_sac_actor, "ppo": make_ppo_actor}


def trainer(algo_name: str):
    """The training loop of `algo_name`: `(cfg, env, eval_env, tracker, out_dir, resume, init, style)`."""
    return TRAINERS[algo_name]


def load_actor(policy_path, action_spec, algo: str | None = None):
    """The actor saved in a policy.pt or checkpoint.pt (SAC or PPO), for `action_spec`; `algo`, when
    given, must be the one that wrote it."""
    state = saved_policy(policy_path, algo)
    extra = {"activation": state.get("activation", "tanh")} if state["algo"] == "ppo" else {}
    actor = ACTORS[state["algo"]](state["obs_dim"], action_spec, state["hidden_sizes"],
                                  obs_key=state.get("obs_key", "observation"), **extra)
    actor.load_state_dict(state["actor"])
    return actor

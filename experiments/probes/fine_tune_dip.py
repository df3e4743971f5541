"""Why the α = 0 control loses the task (issue 39): the fine-tune's first SAC actor steps, offline, from a built chain.

    python experiments/probes/fine_tune_dip.py tracking=mlflow tracking.uri=sqlite:///STORE/mlflow.db [profile=quick ...]

From the base's checkpoint (its kept actor, critics and α) and its last 50k transitions, the fine-tune's SAC
(`stages.finetune_setup.finetune_cfg`: lr 1e-4, a fresh Adam) takes actor + critic + α steps on the env reward alone,
no collection, and the mode return on 10 fresh episodes is measured after 0, 100, 200, 400, 800 and 1,600 steps,
with the largest weight change of the actor: per arm, the actor's rate (1e-4, 1e-5) and finetune.start_kl's β
(0, 0.1, 1, 10; styleshot.algos.trust). The prerequisites are reused from the store (run it with the code that
built them, or it rebuilds them).
"""

import sys

import torch
from tensordict import TensorDict

from styleshot.algos.checkpoint import load_checkpoint
from styleshot.algos.common import evaluate_policy, load_init_state
from styleshot.algos.sac import make_sac, sac_update
from styleshot.algos.trust import StartTrustRegion
from styleshot.config import compose
from styleshot.envs import make_env, make_eval_env, max_episode_steps
from styleshot.stages import pretrain
from styleshot.stages.finetune_setup import finetune_cfg

ARMS = [(1e-4, 0.0), (1e-5, 0.0), (1e-4, 0.1), (1e-4, 1.0), (1e-4, 10.0)]  # (actor lr, start_kl β)
CHECKPOINTS = [100, 200, 400, 800, 1600]


def arm(cfg, state: dict, actor_lr: float, beta: float) -> list[tuple[int, float, float]]:
    """(steps, mode return, largest |Δw| of the actor) after each of CHECKPOINTS steps of one arm."""
    torch.manual_seed(0)
    cfg.algo.optim.actor_lr = actor_lr
    env = make_env(cfg.env, seed=0, num_envs=1)
    actor, loss, target_updater, optim, buffer = make_sac(cfg.algo, env)
    load_init_state(loss, state, env, "observation")
    data = TensorDict(state["buffer"], batch_size=[state["buffer_len"]])[-50000:]
    buffer.extend(data.select("observation", "action", ("next", "observation"), ("next", "reward"),
                              ("next", "done"), ("next", "terminated")))
    trust = StartTrustRegion(actor, beta) if beta else None
    episodes = make_eval_env(cfg.env, seed=1234, episodes=10)
    start = {k: v.clone() for k, v in loss.actor_network_params.flatten_keys().items()}

    def measure(steps: int) -> tuple[int, float, float]:
        now = loss.actor_network_params.flatten_keys()
        drift = max((now[k] - start[k]).abs().max().item() for k in start.keys())
        return steps, evaluate_policy(actor, episodes, 10, max_episode_steps(cfg.env))["eval/return"], drift

    rows, done = [measure(0)], 0
    for steps in CHECKPOINTS:
        for _ in range(steps - done):
            sac_update(loss, optim, target_updater, buffer.sample(), trust=trust)
        done = steps
        rows.append(measure(steps))
    return rows


def main(overrides: list[str]) -> None:
    torch.set_num_threads(1)
    job = compose(["env=hopper", "finetune/method=paper", "reward.alpha=0", *overrides])
    state = load_checkpoint(pretrain.ensure(job, "checkpoint.pt"))  # the base's key: the job's config, not the fine-tune's
    cfg = finetune_cfg(job)
    print("actor lr | β    | mode return after " + " / ".join(str(s) for s in [0, *CHECKPOINTS]) + " steps | largest |Δw|")
    for actor_lr, beta in ARMS:
        rows = arm(cfg, state, actor_lr, beta)
        print(f"{actor_lr:8.0e} | {beta:4g} | " + " / ".join(f"{r:,.0f}" for _, r, _ in rows) + f" | {rows[-1][2]:.1e}",
              flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])

"""Smoke pretraining with SAC and PPO into a real (tmp) MLflow store; determinism; resume."""

from __future__ import annotations

import pytest
import torch

from conftest import SMOKE, all_runs, client_for, compose_cfg, store_overrides
from styleshot.run import dispatch

LOSSES = {"sac": ["train/loss_actor", "train/loss_qvalue", "train/loss_alpha"],
          "ppo": ["train/loss_objective", "train/loss_critic"]}


@pytest.mark.parametrize("algo", ["sac", "ppo"])
def test_smoke_pretrain_logs_metrics_and_checkpoint(algo, in_tmp):
    cfg = compose_cfg(["stage=pretrain", f"algo={algo}", *SMOKE, *store_overrides(in_tmp)])
    result = dispatch(cfg)
    client = client_for(in_tmp)
    (run,) = all_runs(client)
    assert run.info.status == "FINISHED"
    for key in ["train/episode_return", "train/fps", "eval/return", *LOSSES[algo]]:
        assert key in run.data.metrics, key
    history = client.get_metric_history(run.info.run_id, "eval/return")
    assert history[-1].step == result["frames"] == cfg.algo.total_frames
    assert run.data.params["seed"] == "42" and run.data.params["algo.name"] == algo
    assert run.data.tags["styleshot.content_key"]
    names = {a.path for a in client.list_artifacts(run.info.run_id)}
    assert {"checkpoint.pt", "policy.pt"} <= names
    # The logged policy is loadable without pickle and is the trained actor.
    local = client.download_artifacts(run.info.run_id, "policy.pt", str(in_tmp))
    state = torch.load(local, weights_only=True)
    assert state["algo"] == algo and state["obs_dim"] == 11 and state["act_dim"] == 3
    for k, v in result["actor"].state_dict().items():
        assert torch.equal(state["actor"][k], v), k
    # The training state on disk is the size of what it holds: no view drags a buffer's whole
    # preallocated storage (algo.buffer_size rows) into the file.
    ckpt = torch.load(result["checkpoint"], weights_only=True)
    held = sum(t.numel() * t.element_size() for t in tensors(ckpt))
    assert result["checkpoint"].stat().st_size < 1.2 * held + 2**20, (result["checkpoint"].stat().st_size, held)
    if algo == "sac":
        assert ckpt["buffer_len"] == cfg.algo.total_frames and held > 100 * ckpt["buffer_len"]


def tensors(tree):
    """Every tensor in a nested dict/list."""
    if isinstance(tree, torch.Tensor):
        yield tree
    elif isinstance(tree, dict):
        for v in tree.values():
            yield from tensors(v)
    elif isinstance(tree, (list, tuple)):
        for v in tree:
            yield from tensors(v)


def test_smoke_run_repeats_to_the_same_numbers(tmp_path, monkeypatch):
    results = []
    for i in range(2):
        d = tmp_path / str(i)
        d.mkdir()
        monkeypatch.chdir(d)
        results.append(dispatch(compose_cfg(["stage=pretrain", *SMOKE, "tracking=none"])))
    a, b = results
    assert a["metrics"]["eval/return"] == b["metrics"]["eval/return"]
    assert a["metrics"]["train/loss_qvalue"] == b["metrics"]["train/loss_qvalue"]
    for k, v in a["actor"].state_dict().items():
        assert torch.equal(v, b["actor"].state_dict()[k]), k
    # A different seed gives a different policy.
    monkeypatch.chdir(tmp_path)
    c = dispatch(compose_cfg(["stage=pretrain", *SMOKE, "tracking=none", "seed=7"]))
    assert c["metrics"]["train/loss_qvalue"] != a["metrics"]["train/loss_qvalue"]


@pytest.mark.long
@pytest.mark.parametrize("algo,half,full", [("sac", 200, 400), ("ppo", 512, 1024)])
def test_resume_continues_the_same_run(algo, half, full, in_tmp):
    store = store_overrides(in_tmp)
    first = dispatch(compose_cfg(["stage=pretrain", f"algo={algo}", *SMOKE, *store, f"algo.total_frames={half}"]))
    ckpt = torch.load(first["checkpoint"], weights_only=True)
    assert ckpt["frames"] == half and ckpt["kind"] == "train_state"
    if algo == "sac":
        assert ckpt["buffer_len"] == half
    second = dispatch(compose_cfg(["stage=pretrain", f"algo={algo}", *SMOKE, *store,
                                   f"algo.total_frames={full}", f"resume={first['checkpoint']}"]))
    assert second["frames"] == full
    client = client_for(in_tmp)
    (run,) = all_runs(client)  # the same run, continued
    assert run.info.run_id == ckpt["run_id"] and run.info.status == "FINISHED"
    steps = [m.step for m in client.get_metric_history(run.info.run_id, "train/fps")]
    assert max(s for s in steps if s <= half) == half and max(steps) == full
    # Training went on from the checkpoint's weights and optimiser: a resume with nothing left to train
    # keeps the checkpoint's actor exactly, and the continued run's Adam counted both halves' updates,
    # as many as one uninterrupted run of `full` frames makes.
    idle = dispatch(compose_cfg(["stage=pretrain", f"algo={algo}", *SMOKE, "tracking=none",
                                 f"algo.total_frames={half}", f"resume={first['checkpoint']}"]))
    kept = torch.load(idle["policy"], weights_only=True)["actor"]
    assert all(torch.equal(kept[k], v) for k, v in ckpt["policy"]["actor"].items())
    straight = dispatch(compose_cfg(["stage=pretrain", f"algo={algo}", *SMOKE, "tracking=none", f"algo.total_frames={full}"]))
    resumed = torch.load(second["checkpoint"], weights_only=True)
    assert adam_steps(resumed) == adam_steps(torch.load(straight["checkpoint"], weights_only=True)) > adam_steps(ckpt) > 0


def adam_steps(state: dict) -> int:
    """The update count Adam keeps in a training state (the same for every parameter)."""
    return int(next(iter(state["optim"]["state"].values()))["step"])


def test_collection_policy_draws_the_actors_own_actions():
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from styleshot.algos.sac import make_collection_policy, make_sac_actor
    from styleshot.envs import make_env

    cfg = compose_cfg(SMOKE)
    env = make_env(cfg.env, seed=0)
    actor = make_sac_actor(11, env.action_spec_unbatched, [32, 32])
    td = env.rollout(20, break_when_any_done=False)
    policy = make_collection_policy(actor)
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        torch.manual_seed(3)
        expected = actor(td.clone())["action"]
        torch.manual_seed(3)
        got = policy(td.clone())["action"]
    assert torch.equal(got, expected)
    assert got.abs().max() < 1 and got.std() > 0.1  # sampled, inside the bounds
    assert {id(p) for p in policy.parameters()} <= {id(p) for p in actor.parameters()}  # shared weights


def test_sac_keeps_its_best_evaluation_and_scores_it_on_fresh_episodes(in_tmp):
    """`algo.keep_best`: the kept weights are those of the best periodic evaluation (the last
    weights a candidate too); the saved policy and the warm-start checkpoint hold them."""
    cfg = compose_cfg(["stage=pretrain", *SMOKE, *store_overrides(in_tmp), "profile.eval_every_frames=100",
                       "profile.budget.sac.total_frames=600", "seed=73"])
    assert cfg.algo.keep_best
    result = dispatch(cfg)
    client = client_for(in_tmp)
    (run,) = all_runs(client)
    history = [(m.step, m.value) for m in client.get_metric_history(run.info.run_id, "eval/return")]
    periodic = history[:-1]  # the last entry is the kept weights' fresh evaluation
    assert [s for s, _ in periodic] == [100, 200, 300, 400, 500]
    candidates = periodic + [(600, run.data.metrics["eval/last_return"])]
    best_frames, best_return = max(candidates, key=lambda c: c[1])
    assert run.data.metrics["eval/kept_frames"] == best_frames < 600  # at seed 73 an earlier evaluation wins
    assert run.data.metrics["eval/kept_selection_return"] == pytest.approx(best_return)
    ckpt = torch.load(client.download_artifacts(run.info.run_id, "checkpoint.pt", str(in_tmp)), weights_only=False)
    assert ckpt["best"]["frames"] == best_frames
    assert all(torch.equal(ckpt["loss"][k], v) for k, v in ckpt["best"]["loss"].items())
    policy = torch.load(result["policy"], weights_only=True)["actor"]
    assert all(torch.equal(policy[k], v) for k, v in result["actor"].state_dict().items())
    # The fresh evaluation is its own number: the kept weights on new episodes, not the selection score.
    assert history[-1][0] == 600 and run.data.metrics["eval/return"] == pytest.approx(history[-1][1])


def test_critic_warmup_trains_the_critics_before_the_actor(in_tmp, monkeypatch):
    """`algo.learning_starts` frames only collect; the updates of the next `algo.critic_warmup_frames`
    frames move the critics and leave the actor and α as they were; then all three train."""
    import styleshot.algos.sac as sac

    cfg = compose_cfg(["stage=pretrain", *SMOKE, *store_overrides(in_tmp), "algo.keep_best=false",
                       "profile.budget.sac.total_frames=500", "algo.learning_starts=300", "algo.critic_warmup_frames=100"])
    moved = []  # per update: (critic-only, actor moved, critics moved, alpha moved)
    real_update = sac.sac_update

    def recording_update(loss, *args, **kwargs):
        before = [p.detach().clone() for p in (*loss.actor_network_params.values(True, True),
                                                *loss.qvalue_network_params.values(True, True), loss.log_alpha)]
        out = real_update(loss, *args, **kwargs)
        after = [*loss.actor_network_params.values(True, True), *loss.qvalue_network_params.values(True, True), loss.log_alpha]
        n_actor = len(list(loss.actor_network_params.values(True, True)))
        changed = [not torch.equal(b, a) for b, a in zip(before, after)]
        moved.append((kwargs["critic_only"],
                      any(changed[:n_actor]), any(changed[n_actor:-1]), changed[-1]))
        return out

    monkeypatch.setattr(sac, "sac_update", recording_update)
    dispatch(cfg)
    # Batches of 100: none before 300 frames; at 300 and 400 the critics only; at 500 everything.
    assert [m[0] for m in moved] == [True] * 200 + [False] * 100
    assert all(critics and not actor and not alpha for _, actor, critics, alpha in moved[:200])
    assert all(actor and critics and alpha for _, actor, critics, alpha in moved[200:])


def test_n_step_transitions_sum_rewards_up_to_the_episode_and_batch_ends():
    """Step t's reward is the discounted sum of the next min(n, to its episode's end, to the batch's end)
    rewards, each reward key on its own; its `next` entries are step t + k - 1's; steps_to_next_obs = k."""
    from tensordict import TensorDict

    from styleshot.algos.sac import n_step_transitions

    T, gamma = 7, 0.5
    done = torch.tensor([0, 0, 1, 0, 0, 0, 0], dtype=torch.bool).view(T, 1)  # an episode ends at step 2
    batch = TensorDict({"observation": torch.arange(T, dtype=torch.float32).view(T, 1),
                        "next": {"observation": torch.arange(1, T + 1, dtype=torch.float32).view(T, 1),
                                 "reward": torch.arange(1, T + 1, dtype=torch.float32).view(T, 1),
                                 "style_reward": torch.full((T, 1), 10.0),
                                 "done": done, "terminated": done.clone()}}, batch_size=[T])
    out = n_step_transitions(batch, 3, gamma, ["reward", "style_reward"])
    assert out["steps_to_next_obs"].view(-1).tolist() == [3, 2, 1, 3, 3, 2, 1]
    assert out["next", "reward"].view(-1).tolist() == [1 + 0.5 * 2 + 0.25 * 3, 2 + 0.5 * 3, 3,
                                                       4 + 0.5 * 5 + 0.25 * 6, 5 + 0.5 * 6 + 0.25 * 7, 6 + 0.5 * 7, 7]
    assert out["next", "style_reward"].view(-1).tolist() == [17.5, 15, 10, 17.5, 17.5, 15, 10]
    assert out["next", "observation"].view(-1).tolist() == [3, 3, 3, 6, 7, 7, 7]  # step t + k - 1's next
    assert out["next", "terminated"].view(-1).tolist() == [True, True, True, False, False, False, False]
    assert torch.equal(out["observation"], batch["observation"])
    assert n_step_transitions(batch, 1, gamma, ["reward"]) is batch


def test_the_sac_target_bootstraps_with_gamma_to_the_steps_taken():
    """SACLoss's TD(0) estimator reads steps_to_next_obs: the target of a k-step transition is
    r + gamma^k (1 - terminated) V(s_{t+k})."""
    from tensordict import TensorDict

    cfg = compose_cfg(SMOKE)
    from styleshot.algos.sac import make_sac_loss, make_sac_actor, make_qvalue
    from styleshot.envs import make_env

    env = make_env(cfg.env, seed=0)
    spec = env.action_spec_unbatched
    loss, _ = make_sac_loss(cfg.algo, make_sac_actor(11, spec, [8]), make_qvalue(11, 3, [8]), spec)
    td = TensorDict({"steps_to_next_obs": torch.tensor([[1], [4]]),
                     "next": {"reward": torch.tensor([[1.0], [1.0]]), "done": torch.zeros(2, 1, dtype=torch.bool),
                              "terminated": torch.zeros(2, 1, dtype=torch.bool),
                              "state_value": torch.tensor([[2.0], [2.0]])}}, batch_size=[2])
    target = loss.value_estimator.value_estimate(td).view(-1)
    gamma = cfg.algo.gamma
    assert target.tolist() == pytest.approx([1 + gamma * 2, 1 + gamma ** 4 * 2])


def test_an_n_step_base_stores_n_step_transitions(in_tmp, monkeypatch):
    """algo.n_steps=5: the buffer holds steps_to_next_obs of 1..5, the smoke base trains on them."""
    import styleshot.algos.sac as sac

    cfg = compose_cfg(["stage=pretrain", *SMOKE, *store_overrides(in_tmp), "algo.n_steps=5", "algo.keep_best=false"])
    seen = []
    real = sac.n_step_transitions
    monkeypatch.setattr(sac, "n_step_transitions", lambda *a: seen.append(real(*a)) or seen[-1])
    result = dispatch(cfg)
    steps = torch.cat([s["steps_to_next_obs"].view(-1) for s in seen])
    assert steps.max() == 5 and steps.min() >= 1 and (steps == 5).float().mean() > 0.5
    assert result["frames"] == cfg.algo.total_frames


@pytest.mark.long
def test_a_build_is_the_same_whatever_the_thread_count(tmp_path, monkeypatch):
    """A base trains at one thread whatever `threads` says, so a content key names one set of weights:
    `make run` (threads=2) and a sweep (threads=1) reuse the same base; the job's threads come back after."""
    monkeypatch.chdir(tmp_path)
    before = torch.get_num_threads()
    try:
        one = dispatch(compose_cfg(["stage=pretrain", *SMOKE, "tracking=none", "threads=1"]))
        two = dispatch(compose_cfg(["stage=pretrain", *SMOKE, "tracking=none", "threads=2"]))
        assert torch.get_num_threads() == 2  # the job's own count, back after its build
    finally:
        torch.set_num_threads(before)
    for k, v in one["actor"].state_dict().items():
        assert torch.equal(v, two["actor"].state_dict()[k]), k


@pytest.mark.long
def test_the_base_is_the_best_of_its_candidates_on_fresh_episodes(in_tmp):
    """`algo.candidates=2`: two seeds' builds, each a pretrain run of its own (built side by side); the
    base is the one with the higher mode return on the choosing episodes, its policy that candidate's,
    and its reported returns come from other episodes."""
    from styleshot.stages import pretrain

    store = store_overrides(in_tmp)
    cfg = compose_cfg(["stage=pretrain", *SMOKE, *store, "algo.candidates=2", "profile.candidate_jobs=2", "seed=73"])
    result = dispatch(cfg)
    client = client_for(in_tmp)
    runs = {r.data.tags["styleshot.content_key"]: r for r in all_runs(client)}
    assert len(runs) == 3 and all(r.info.status == "FINISHED" for r in runs.values())
    base = runs[pretrain.content_key(cfg, 73)]
    scores = [base.data.metrics[f"candidates/{i}/choose_return"] for i in range(2)]
    assert scores[0] != scores[1]
    chosen = int(base.data.metrics["pretrain/chosen"])
    assert chosen == result["chosen"] == scores.index(max(scores))
    assert base.data.metrics["pretrain/chosen_seed"] == 73 + pretrain.CANDIDATE_SEED_STRIDE * chosen
    # Each candidate is the one-candidate build of its seed (the same key), and the base's policy is the chosen one's.
    candidate = runs[pretrain.content_key(pretrain.candidate_cfg(cfg, 73, chosen), 73 + 1000 * chosen)]
    kept = torch.load(client.download_artifacts(candidate.info.run_id, "policy.pt", str(in_tmp)), weights_only=True)
    got = torch.load(client.download_artifacts(base.info.run_id, "policy.pt", str(in_tmp)), weights_only=True)
    assert all(torch.equal(got["actor"][k], v) for k, v in kept["actor"].items())
    assert base.data.metrics["eval/return"] != max(scores)  # reported on episodes of their own
    assert "eval/sampled/return" in base.data.metrics
    # A job that needs the base reuses it, no candidate trained again; its warm start is the chosen candidate's state.
    job = compose_cfg([*SMOKE, *store, "algo.candidates=2", "pipeline.seed=73"])
    state = torch.load(pretrain.ensure(job, "checkpoint.pt"), weights_only=True)
    assert state["kind"] == "train_state" and state["buffer_len"] == cfg.algo.total_frames
    assert all(torch.equal(state["policy"]["actor"][k], v) for k, v in kept["actor"].items())
    assert len(all_runs(client)) == 3


def test_layer_normalised_critics():
    from styleshot.algos.sac import make_qvalue

    plain, normed = (make_qvalue(11, 3, [64, 64], layer_norm=flag) for flag in (False, True))
    kinds = [type(m).__name__ for m in normed.module.modules()]
    assert kinds.count("LayerNorm") == 2 and "LayerNorm" not in [type(m).__name__ for m in plain.module.modules()]

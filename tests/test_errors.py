"""Bad input from the command line: one clear sentence, a non-zero exit, no run left RUNNING."""

from __future__ import annotations

import pytest

from conftest import all_runs, client_for, run_cli

BASE = ["stage=pretrain", "profile=smoke"]

ONE_SENTENCE = [
    (["style=selfish"], "Unknown style 'selfish' for this env: expected one of smooth, energy, posture, speed."),
    (["style=vector", "style.vector=[1,0]"], "style.vector has 2 entries but this env has 4 styles"),
    (["style=vector", "style.vector=[0,0,0,0]"], "style.vector is all zeros"),
    (["resume=/no/such/checkpoint.pt"], "Checkpoint '/no/such/checkpoint.pt' does not exist"),
    (["tracking.uri=bogus://nowhere"], "tracking.uri 'bogus://nowhere' cannot be opened"),
    (["tracking.uri=http://127.0.0.1:9"], "tracking.uri 'http://127.0.0.1:9' cannot be opened"),
    (["tracking=server"], "tracking=server reads MLFLOW_TRACKING_URI, which is not set: export it"),
    (["stage=evaluate"], "stage=evaluate needs evaluate.policy=PATH"),
    (["stage=experts", "algo=ppo"], "stage=experts fine-tunes the SAC base policy: use algo=sac, not algo=ppo."),
    (["algo.optim.critic_lr=0"], "algo.optim.critic_lr must be a number above 0, got 0."),
    (["algo.optim.actor_lr=fast"], "algo.optim.actor_lr must be a number above 0, got 'fast'."),
    (["algo=ppo", "algo.optim.lr=-1e-3"], "algo.optim.lr must be a number above 0, got -0.001."),
    (["finetune.lr=0"], "finetune.lr must be a number above 0, got 0.0."),
    (["device=gpu"], "device must be cpu, cuda or cuda:N, got 'gpu'."),
    (["+env.shaping.speed.gym_kwargs.healthy_rewards=0"], "env.shaping.speed.gym_kwargs.healthy_rewards is not a "
     "Hopper-v5 argument: expected one of"),
    (["env.shaping.posture.gym_kwargs.healthy_angle_range=[-0.3,0.3]"], "env.shaping.posture.gym_kwargs."
     "healthy_angle_range must be [low, high] with -0.2 <= low < high <= 0.2 (inside v5's own termination), got [-0.3, 0.3]."),
    (["env.shaping.smooth.power=0"], "env.shaping.smooth.power is the exponent of the smooth expert's |a_t - a_t-1| "
     "penalty, a number above 0, got 0."),
    (["env.shaping.posture.frames_scale=0"], "env.shaping.posture.frames_scale is that expert's budget as a multiple of "
     "profile.expert_frames, a number above 0, got 0."),
    (["profile.expert_lr=-1e-4"], "profile.expert_lr must be a number above 0, got -0.0001."),
    (["profile.expert_frames_per_batch=0"], "profile.expert_frames_per_batch must be a whole number of frames above 0, got 0."),
    (["algo.total_frames=0"], "algo.total_frames must be a whole number of frames, 1 or more, got 0."),
    (["algo.frames_per_batch=0"], "algo.frames_per_batch must be a whole number of frames, 1 or more, got 0."),
    (["finetune.total_frames=-5"], "finetune.total_frames must be a whole number of frames, 1 or more, got -5."),
    (["profile.expert_frames=0"], "profile.expert_frames must be a whole number of frames, 1 or more, got 0."),
    (["profile.checkpoint_every_batches=0"], "profile.checkpoint_every_batches must be a whole number of batches, 1 or more, got 0."),
    (["profile.eval_every_frames=-1"], "profile.eval_every_frames must be a whole number of frames, 0 (evaluate only at the end) or more, got -1."),
    (["env.statistics.speed=height"], "env.statistics.speed='height' is not a behaviour statistic: expected one of action_change, energy, abs_angle, x_vel."),
    (["env.style_margin=-0.1"], "env.style_margin is the share an expert must beat the base by, from 0 up to but not including 1, got -0.1."),
    (["env.expert_return_floor=-1"], "env.expert_return_floor is a share of the base's return, 0 or more, got -1.0."),
    (["env.expert_constraint_lr=0"], "env.expert_constraint_lr must be a number above 0, got 0.0."),
    (["env.expert_constraint_return_floor=-0.5"], "env.expert_constraint_return_floor must be a number above 0, got -0.5."),
    (["env.expert_constraint=true", "env.style_margin=0.9"], "env.style_margin + env.expert_constraint_margin is the share a "
     "constrained expert's statistic moves from the base's, below 1, got 1.00."),
    (["env.regime_noise=0"], "env.regime_noise is the mode_noise regime's standard deviation in action units, above 0, got 0.0."),
    (["algo.candidates=0"], "algo.candidates must be a whole number, 1 or more, got 0."),
    (["profile.candidate_jobs=0"], "profile.candidate_jobs must be a whole number, 1 or more, got 0."),
    (["threads=-1"], "threads must be a whole number of torch threads, 0 (torch's default) or more, got -1."),
    (["tracking.lease_timeout_s=0"], "tracking.lease_timeout_s must be a number of seconds above 0, got 0.0."),
    (["tracking.lease_poll_s=-1"], "tracking.lease_poll_s must be a number of seconds above 0, got -1.0."),
    (["tracking.build_wait_s=0"], "tracking.build_wait_s must be a number of seconds above 0, got 0.0."),
    (["tracking.unreachable_s=-5"], "tracking.unreachable_s must be a number of seconds above 0, got -5.0."),
    (["profile.expert_critic_warmup_frames=-5"], "profile.expert_critic_warmup_frames must be a whole number of frames, 0 or more, got -5."),
    (["reward.env_weight=-1"], "reward.env_weight must be 0 or more (0: the style reward alone), got -1.0."),
    (["algo.n_steps=0"], "algo.n_steps must be a whole number of steps, 1 or more (1: TD(0)), got 0."),
    (["finetune.probe.n_steps=-3"], "finetune.probe.n_steps must be a whole number of steps, 1 or more (1: TD(0)), got -3."),
    (["finetune.probe.base_buffer_n_steps=0"], "finetune.probe.base_buffer_n_steps must be a whole number of steps, 1 or more"),
    (["finetune.probe.base_buffer_n_steps=5"], "finetune.probe.base_buffer_n_steps=5 needs the fine-tune's own n-step target"),
    (["finetune.probe.noise_correlation=1"], "finetune.probe.noise_correlation is the exploration noise's correlation from one step to the next, from 0 (white) up to but not including 1, got 1.0."),
    (["finetune.probe.noise_correlation=-0.5"], "finetune.probe.noise_correlation is the exploration noise's correlation"),
    (["finetune.algo=ppo", "finetune.probe.noise_correlation=0.9"], "finetune.probe.noise_correlation correlates SAC's collection noise; a finetune.algo=ppo"),
    (["algo=ppo", "finetune.probe.n_steps=5"], "finetune.probe.n_steps is SAC's n-step TD target; a finetune.algo=ppo fine-tune has its own value estimator"),
    (["finetune.algo=ppo", "finetune.probe.n_steps=5"], "finetune.probe.n_steps is SAC's n-step TD target; a finetune.algo=ppo"),
    (["finetune.algo=dqn"], "finetune.algo must be the base's algorithm (algo=sac) or, on env=hopper with algo=sac, ppo; got finetune.algo=dqn."),
    (["algo=ppo", "finetune.algo=sac"], "finetune.algo must be the base's algorithm (algo=ppo)"),
    (["finetune.algo=ppo", "reward.observe_style=true"], "finetune.algo=ppo cannot be combined with reward.observe_style"),
    (["finetune.probe.credit=-1"], "finetune.probe.credit must be 0 or more (0: the paper's reward), got -1.0."),
    (["finetune.probe.credit=1", "reward.observe_style=true"], "finetune.probe.credit scores a single agent's windows once per batch"),
    (["finetune.probe.credit=1", "reward.scoring=step"], "finetune.probe.credit scores a single agent's windows once per batch"),
    (["finetune.probe.credit=1", "finetune.probe.task_constraint=true"], "finetune.probe.credit and finetune.probe.task_constraint cannot be combined"),
    (["profile.video_every=0"], "profile.video_every must be a whole number of steps, 1 or more, got 0."),
    (["profile.eval_episodes=0"], "profile.eval_episodes must be a whole number of episodes, 1 or more, got 0."),
    (["env=overcooked", "algo=ppo", "algo.eval_episodes=0"],
     "algo.eval_episodes must be a whole number of episodes, 1 or more, got 0."),
    (["algo.learning_starts=-1"], "algo.learning_starts must be a whole number of frames, 0 or more, got -1."),
    (["stage=baseline"], "stage=baseline needs the policy to build: baseline=bc (behaviour cloning), baseline=gail"),
    (["stage=baseline", "baseline=multitask", "finetune.probe.credit=1"], "baseline=multitask trains a SAC policy that reads [observation, z]"),
    (["stage=baseline", "baseline=multitask", "baseline.named_share=2"], "baseline.named_share is a share of the episodes, from 0 to 1, got 2.0."),
    (["finetune.init=scratch"], "finetune.init is the policy a fine-tune starts from: base or multitask, got 'scratch'."),
    (["finetune.init=multitask", "reward.observe_style=true"], "finetune.init=multitask starts from a SAC policy that reads"),
    (["stage=baseline", "baseline=gail", "style=smooth", "finetune.init=multitask"],
     "finetune.init=multitask starts the style reward's fine-tune; baseline=gail fine-tunes the base on GAIL's reward"),
    (["stage=baseline", "baseline=bc", "style=mix_0011"], "baseline=bc learns from demonstrations, and style=mix_0011 has none: "
     "use style=demo style.demo=PATH or one of the experts' styles (smooth, energy, posture, speed)."),
    (["stage=baseline", "baseline=bc", "style=vector", "style.vector=[1,0,0,1]"],
     "baseline=bc learns from demonstrations, and style=vector has none"),
    (["stage=baseline", "baseline=gail", "style=mix_1010"], "baseline=gail learns from demonstrations, and style=mix_1010 has none"),
    (["stage=baseline", "baseline=gail", "style=smooth", "finetune.algo=ppo"],
     "baseline=gail fine-tunes the base with SAC on GAIL's reward alone: it needs finetune.algo=sac"),
    (["stage=baseline", "baseline=gail", "style=smooth", "baseline.updates_per_batch=0"],
     "baseline.updates_per_batch must be a whole number, 1 or more, got 0."),
    (["stage=baseline", "baseline=bc", "style=smooth", "baseline.epochs=0"], "baseline.epochs must be a whole number, 1 or more, got 0."),
    (["stage=baseline", "baseline=bc", "style=smooth", "baseline.min_updates=-1"], "baseline.min_updates must be a whole number of updates"),
    (["stage=baseline", "baseline=bc", "style=smooth", "baseline.lr=0"], "baseline.lr must be a number above 0, got 0.0."),
    (["env=overcooked", "algo=ppo", "stage=baseline", "baseline=bc"], "env=overcooked has no stage=baseline"),
    (["stage=finetune", "style=random", "style.index=200"], "style.index must lie in [0, 200), got 200."),
    (["stage=finetune", "style=random", "style.index=-1"], "style.index must lie in [0, 200), got -1."),
    (["env=overcooked", "algo=ppo", "algo.frames_per_batch=801"], "algo.frames_per_batch (801) must be a multiple of "
     "env.num_envs (8): each batch takes the same number of steps from every env."),
    (["finetune.num_envs=0"], "finetune.num_envs must be a whole number of envs above 0, got 0."),
    (["finetune.method=anchored"], "finetune.method is a config group: choose it with finetune/method=NAME (paper, "
     "anchored or adversarial), its settings with finetune.method.KEY=VALUE; got finetune.method=anchored."),
    (["stage=finetune", "finetune/method=adversarial", "env=overcooked", "algo=ppo"], "finetune/method=adversarial pays SAC's sampled "
     "minibatches on env=hopper; a finetune.algo=ppo fine-tune on env=overcooked cannot run it yet: use finetune/method=paper."),
    (["stage=finetune", "finetune/method=adversarial", "algo.n_steps=3"], "finetune/method=adversarial pays each sampled step by its own "
     "window's features: it needs the one-step TD target"),
    (["finetune/method=adversarial", "finetune.method.replay_windows=0"], "finetune.method.replay_windows must be a whole "
     "number, 1 or more, got 0."),
    (["stage=finetune", "finetune/method=adversarial", "finetune.probe.task_constraint=true"], "finetune/method=adversarial fine-tunes the "
     "base policy on its own inputs with its own floor"),
    (["stage=finetune", "finetune/method=anchored", "algo=ppo"], "finetune/method=anchored (env=hopper's default) puts the "
     "target's pairs into SAC's actor loss; a finetune.algo=ppo fine-tune cannot run it: use finetune/method=paper."),
    (["stage=finetune", "env=overcooked", "algo=ppo", "finetune/method=anchored"], "a finetune.algo=ppo fine-tune cannot run it"),
    (["finetune/method=anchored", "finetune.method.task_floor=1.5"], "finetune.method.task_floor is a share of the base's "
     "return, from 0 to 1, got 1.5."),
    (["finetune/method=anchored", "finetune.method.bc_weight=0"], "finetune.method.bc_weight must be a number above 0, got 0.0."),
    (["finetune/method=anchored", "finetune.method.batch_size=0"], "finetune.method.batch_size must be a whole number, 1 or more, got 0."),
    (["stage=finetune", "finetune/method=anchored", "reward.observe_style=true"], "finetune/method=anchored fine-tunes the base policy on its "
     "own inputs with its own floor: it needs finetune.init=base"),
    (["stage=finetune", "finetune.algo=ppo"], "finetune/method=anchored (env=hopper's default) puts the target's pairs "
     "into SAC's actor loss; a finetune.algo=ppo fine-tune cannot run it: use finetune/method=paper."),
]


def cli_cases(rows: list, ids: list, default: int) -> list:
    """`rows` as parametrize cases: the first `default` run in `make test`, the rest (each a fresh CLI process of
    ~10 s, down the same path) are marked `long` and run in `make test-long`."""
    return [pytest.param(*row, id=name, marks=() if i < default else pytest.mark.long)
            for i, (row, name) in enumerate(zip(rows, ids))]


def assert_no_running_runs(tmp_path):
    if (tmp_path / "mlruns" / "mlflow.db").exists():
        assert all(r.info.status != "RUNNING" for r in all_runs(client_for(tmp_path)))


@pytest.mark.parametrize("args,message", cli_cases(ONE_SENTENCE, [a[-1] for a, _ in ONE_SENTENCE], default=12))
def test_bad_input_is_one_sentence(args, message, tmp_path):
    out = run_cli([*BASE, *args], cwd=tmp_path)
    lines = [line for line in out.stderr.splitlines() if line.strip()]
    assert out.returncode == 2, out.stderr
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], out.stderr
    assert lines[0].rstrip().endswith((".", ")")) or "cannot be opened" in lines[0]
    assert "Traceback" not in out.stderr
    assert_no_running_runs(tmp_path)


GROUP_OPTIONS = [
    (["env=nope"], "env", ["hopper", "overcooked"]),
    (["-m", "algo=sac,nope"], "algo", ["ppo", "sac"]),
    (["algo=nope"], "algo", ["ppo", "sac"]),
    (["style=nope"], "style", ["cooperative", "demo", "mix_0011", "vector"]),
    (["finetune/method=nope"], "finetune/method", ["adversarial", "anchored", "paper"]),
]


@pytest.mark.parametrize("args,group,valid", cli_cases(GROUP_OPTIONS, [" ".join(a) for a, _, _ in GROUP_OPTIONS], default=2))
def test_unknown_group_option_is_named_with_the_valid_ones(args, group, valid, tmp_path):
    """Hydra's own message: the missing option, then the group's options (and no schema among them)."""
    out = run_cli([*BASE, *args], cwd=tmp_path)
    assert out.returncode == 1 and "Traceback" not in out.stderr
    assert f"Could not find '{group}/nope'" in out.stderr, out.stderr
    listed = out.stderr.split(f"Available options in '{group}':")[1].split("Config search path")[0].split()
    assert set(valid) <= set(listed) and not any("schema" in name for name in listed), listed
    if "-m" in args:  # the sweep's parent run was opened before Hydra composed its first job: it ends FAILED
        runs = all_runs(client_for(tmp_path))
        assert [(r.data.tags.get("styleshot.sweep"), r.info.status) for r in runs] == [("true", "FAILED")]
    else:
        assert not (tmp_path / "mlruns").exists()


@pytest.mark.parametrize("override,valid", cli_cases([("reward.kind=cosine", "[cos2, distance]"),
                                                       ("stage=pretrian", "[pretrain, experts, collect"),
                                                       ("env.action_regime=noisy", "[policy, mode_noise]")],
                                                      ["reward.kind", "stage", "env.action_regime"], default=1))
def test_a_choice_outside_its_enum_is_rejected_at_compose_time(override, valid, tmp_path):
    out = run_cli([*BASE, override], cwd=tmp_path)
    assert out.returncode == 1 and f"expected one of {valid}" in out.stderr and "Traceback" not in out.stderr
    assert not (tmp_path / "mlruns").exists()


def test_a_typo_in_a_key_is_hydras_schema_error(tmp_path):
    out = run_cli([*BASE, "algo.batch_sz=3"], cwd=tmp_path)
    assert out.returncode == 1 and "Key 'batch_sz' not in 'SACConfig'" in out.stderr
    assert "Traceback" not in out.stderr


@pytest.mark.long
def test_resume_from_a_policy_another_stages_state_or_a_broken_file_is_one_sentence(tmp_path):
    import torch

    policy = tmp_path / "policy.pt"
    torch.save({"kind": "policy", "algo": "sac"}, policy)
    broken = tmp_path / "broken.pt"
    broken.write_bytes(b"not a checkpoint")
    base_state = tmp_path / "base_checkpoint.pt"
    torch.save({"kind": "train_state", "algo": "sac", "styled": False}, base_state)
    finetune_state = tmp_path / "finetune_checkpoint.pt"
    torch.save({"kind": "train_state", "algo": "sac", "styled": True}, finetune_state)
    for path, message, extra in [(policy, "holds a policy, not a training state", []), (broken, "could not be read", []),
                                 (policy, "resume= continues one training state, but algo.candidates=2 builds several",
                                  ["algo.candidates=2"]),
                                 (finetune_state, "is the training state of a style fine-tune; this command is a base "
                                  "or expert build", []),
                                 # a fine-tune checks its resume= before building anything (none of its chain is here)
                                 (policy, "holds a policy, not a training state", ["stage=finetune"]),
                                 (base_state, "is the training state of a base or expert build; this command is a "
                                  "style fine-tune", ["stage=finetune"])]:
        out = run_cli([*BASE, "tracking=none", f"resume={path}", *extra], cwd=tmp_path)
        lines = [line for line in out.stderr.splitlines() if line.strip()]
        assert out.returncode == 2 and len(lines) == 1 and message in lines[0], out.stderr


def test_device_cuda_without_cuda_is_one_sentence(tmp_path):
    import torch

    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    out = run_cli([*BASE, "tracking=none", "device=cuda"], cwd=tmp_path)
    lines = [line for line in out.stderr.splitlines() if line.strip()]
    assert out.returncode == 2 and lines == ["error: device=cuda but this machine has no CUDA device torch can use: set device=cpu."]

"""Config composition for every option of every group, schema errors and the argv fix."""

from __future__ import annotations

import re

import pytest
from hydra.errors import ConfigCompositionException
from omegaconf import OmegaConf

from conftest import CONF, PROBES, compose_cfg, run_cli
from styleshot.run import move_multirun_flag_first, moved_or_probe

GROUPS = ["env", "algo", "style", "discriminator", "schedule", "profile", "tracking"]
OPTIONS = [(g, p.stem) for g in GROUPS for p in sorted((CONF / g).glob("*.yaml"))]


@pytest.mark.parametrize("group,option", OPTIONS, ids=[f"{g}={o}" for g, o in OPTIONS])
def test_every_option_composes_and_resolves(group, option):
    extra = {"style=vector": ["style.vector=[1,0,0,0]"], "style=demo": ["style.demo=x.h5"]}.get(f"{group}={option}", [])
    cfg = compose_cfg([f"{group}={option}", *extra])
    node = OmegaConf.to_container(cfg, resolve=True)
    if group == "schedule":  # a `_target_` node: the class it names
        assert node[group]["_target_"] == f"styleshot.reward.schedules.{option.capitalize()}Schedule"
    else:
        assert node[group]["name"] == option
    budget = f"{cfg.env.name}_{cfg.algo.name}"  # an env's own budget (env_algo/point_sac.yaml), else the algo's
    assert cfg.algo.total_frames == cfg.profile.budget[budget if budget in cfg.profile.budget else cfg.algo.name]["total_frames"]


PRESETS = sorted(p.stem for p in (CONF / "lever").glob("*.yaml"))
LEVERS = PRESETS + sorted(p.stem for p in (PROBES / "lever").glob("*.yaml"))


def test_the_product_keeps_a_few_named_presets_and_the_studies_arms_live_under_probes():
    """conf/lever/ holds the product's presets only; the steering study's arms and recipes are probes."""
    assert PRESETS == ["control", "paper"] and len(LEVERS) > 20
    assert not {"steer_levers", "diag_style_reward"} & {p.stem for p in (CONF / "experiment").glob("*.yaml")}
    assert not set(PRESETS) & {p.stem for p in (PROBES / "lever").glob("*.yaml")}


@pytest.mark.parametrize("lever", LEVERS)
def test_every_lever_is_the_papers_form_with_its_own_settings(lever):
    """`paper` is the paper's reward and SAC's own target entropy; every other lever (a preset, or a probe
    under experiments/probes/) changes only its settings (a control: the style weight at 0); a command-line
    value still wins over a lever's."""
    probe = lever not in PRESETS
    cfg = compose_cfg([f"+lever={lever}"], probes=probe)
    paper = {"alpha": 0.4, "env_weight": 1.0, "normalize": False, "score_window": None,
             "observe_style": False, "observe_features": False, "observe_action": False, "target_entropy": None, "n_steps": None,
             "algo": "sac", "keep_best": False, "task_constraint": False, "base_buffer_frames": 0, "start_kl": 0.0,
             "base_buffer_n_steps": None, "noise_correlation": 0.0, "credit": 0.0}
    nodes = (cfg.reward, cfg.finetune, cfg.finetune.probe)  # the paper's settings, the fine-tune's, the probes'
    settings = {k: next(node[k] for node in nodes if k in node) for k in paper}
    changed = {k for k, v in settings.items() if v != paper[k]}
    expected = {"paper": set(), "control": {"alpha"}, "low_entropy": {"target_entropy"},
                "low_entropy_control": {"target_entropy", "alpha"}, "low_entropy_short_window": {"target_entropy", "score_window"},
                "style_alone": {"env_weight"}, "normalize": {"normalize"}, "short_window": {"score_window"},
                "observe_style": {"observe_style"}, "observe_features": {"observe_features"}, "n_step": {"n_steps"},
                "low_entropy_n_step": {"target_entropy", "n_steps"},
                "low_entropy_n_step_control": {"target_entropy", "n_steps", "alpha"}, "ppo": {"algo"},
                "low_entropy_n_step_select": {"target_entropy", "n_steps", "keep_best"},
                "low_entropy_n_step_select_control": {"target_entropy", "n_steps", "keep_best", "alpha"},
                "low_entropy_n_step_constrained": {"target_entropy", "n_steps", "keep_best", "task_constraint"},
                "low_entropy_n_step_replay": {"target_entropy", "n_steps", "keep_best", "base_buffer_frames"},
                "low_entropy_n_step_replay_control": {"target_entropy", "n_steps", "keep_best", "base_buffer_frames", "alpha"},
                "low_entropy_replay": {"target_entropy", "keep_best", "base_buffer_frames"},
                "low_entropy_replay_control": {"target_entropy", "keep_best", "base_buffer_frames", "alpha"},
                "low_entropy_replay_observe_action": {"target_entropy", "keep_best", "base_buffer_frames", "observe_action"},
                "low_entropy_replay_observe_action_control": {"target_entropy", "keep_best", "base_buffer_frames",
                                                              "observe_action", "alpha"},
                "low_entropy_n_step_replay_td0": {"target_entropy", "n_steps", "keep_best", "base_buffer_frames",
                                                  "base_buffer_n_steps"},
                "low_entropy_n_step_replay_td0_control": {"target_entropy", "n_steps", "keep_best", "base_buffer_frames",
                                                          "base_buffer_n_steps", "alpha"},
                "replay_correlated_noise": {"base_buffer_frames", "noise_correlation"},
                "replay_correlated_noise_control": {"base_buffer_frames", "noise_correlation", "alpha"},
                "replay_credit": {"base_buffer_frames", "credit"},
                "replay_credit_control": {"base_buffer_frames", "credit", "alpha"},
                "observe_action": {"observe_action"}, "ppo_control": {"algo", "alpha"}}
    assert changed == expected[lever]
    assert (cfg.reward.alpha == 0.0) == lever.endswith("control")
    assert compose_cfg([f"+lever={lever}", "reward.alpha=2"], probes=probe).reward.alpha == 2.0
    if probe:  # a probe is not in the product's tree
        with pytest.raises(ConfigCompositionException, match="lever"):
            compose_cfg([f"+lever={lever}"])


RECIPES = [("conf", p.stem) for p in sorted((CONF / "experiment").glob("*.yaml"))] + \
    [("probes", p.stem) for p in sorted((PROBES / "experiment").glob("*.yaml"))]


def first_of_each(params) -> list[str]:
    """One job of a sweep: each `hydra.sweeper.params` key at its first value, as Hydra's sweeper expands it."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    parsed = OverridesParser.create().parse_overrides([f"{key}={values}" for key, values in params.items()])
    return [f"{o.get_key_element()}={next(iter(o.sweep_string_iterator())) if o.is_sweep_override() else o.get_value_element_as_str()}"
            for o in parsed]


def same_value(held, written: str) -> bool:
    """Whether a composed scalar is the value an override wrote (`1e-4` is 0.0001, `true` is True)."""
    try:
        return float(held) == float(written)
    except (TypeError, ValueError):
        return str(held).lower() == written.lower()


@pytest.mark.parametrize("tree,recipe", RECIPES, ids=[f"{t}:{r}" for t, r in RECIPES])
def test_every_recipe_and_probe_composes_with_the_first_job_of_its_sweep(tree, recipe):
    """Each recipe (conf/experiment/) and each study recipe (experiments/probes/conf/experiment/) composes, and
    so does the first job of its sweep, validated as `styleshot.run` would before anything trains."""
    from styleshot.validation import validate

    probes = tree == "probes"
    cfg = compose_cfg([f"experiment={recipe}"], probes=probes, hydra=True)
    params = OmegaConf.to_container(cfg.hydra.sweeper.params) if cfg.hydra.sweeper.get("params") else {}
    job = compose_cfg([f"experiment={recipe}", *first_of_each(params)], probes=probes)
    if job.style.kind != "demo" and job.stage != "evaluate":  # a demo file or a policy is the user's to give
        validate(job)
    for override in first_of_each(params):  # each swept scalar holds the job's value
        key, value = override.lstrip("+").split("=", 1)
        held = OmegaConf.select(job, key)
        if not OmegaConf.is_config(held) and "/" not in key and key not in ("lever",):
            assert same_value(held, value), (key, held, value)


def test_every_group_has_a_schema():
    from hydra.core.config_store import ConfigStore

    from styleshot.config import register_configs

    register_configs()
    repo = ConfigStore.instance().repo
    for group in GROUPS:
        for path in (CONF / group).glob("*.yaml"):
            first = path.read_text().split("_self_")[0]
            schema = re.search(rf"- /schema/{group}/(\w+)@_here_", first)
            assert schema, f"{path} does not start from a schema"
            assert f"{schema.group(1)}.yaml" in repo["schema"][group], path
        assert group not in repo or not any("schema" in name for name in repo[group])  # not listed as options


@pytest.mark.parametrize("override", ["algo.batch_sz=12", "profile.eval_episods=1", "stag=pretrain", "stage=pretrian",
                                      "reward.kind=cosine", "reward.scoring=window", "evaluate.exploration=greedy"])
def test_schema_rejects_a_typo(override):
    with pytest.raises(ConfigCompositionException):
        compose_cfg([override])


@pytest.mark.parametrize("override", ["algo.batch_size=lots", "profile.eval_episodes=[1,2]", "seed=abc"])
def test_schema_rejects_a_wrong_type(override):
    with pytest.raises(ConfigCompositionException):
        compose_cfg([override])


def test_algorithm_parts_are_instantiable_target_nodes():
    from hydra.utils import instantiate

    import torch

    cfg = compose_cfg(["algo=ppo", "algo.optim._target_=torch.optim.AdamW"])
    optim = instantiate(cfg.algo.optim)([torch.nn.Parameter(torch.zeros(2))])
    assert isinstance(optim, torch.optim.AdamW) and optim.defaults["lr"] == pytest.approx(3e-4)
    rb = instantiate(compose_cfg([]).algo.replay_buffer)
    assert type(rb).__name__ == "TensorDictReplayBuffer" and rb._batch_size == 256


def test_experiment_is_an_optional_group_after_self():
    defaults = list(OmegaConf.load(CONF / "config.yaml").defaults)
    i = defaults.index({"optional experiment": None})
    assert defaults.index("_self_") < i == len(defaults) - 2  # after the base and env_algo; before hparams_search
    cfg = compose_cfg(["experiment=pretrain_seeds"])
    assert cfg.stage == "pretrain"


def test_multirun_flag_moves_to_front():
    argv = ["run", "env=hopper", "style=mix_0011", "-m", "seed=42,56,73"]
    assert move_multirun_flag_first(argv) == ["run", "-m", "env=hopper", "style=mix_0011", "seed=42,56,73"]
    assert move_multirun_flag_first(["run", "a=1"]) == ["run", "a=1"]


def test_cfg_job_prints_the_target_vector(tmp_path):
    out = run_cli(["--cfg", "job", "env=hopper", "style=mix_0011"], cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    style = OmegaConf.create(out.stdout).style
    assert list(style.vector) == [0, 0, 1, 1] and style.name == "mix_0011"


def test_sac_trains_each_network_at_its_own_learning_rate():
    import torch

    from styleshot.algos.sac import make_sac
    from styleshot.envs import make_env
    from styleshot.stages.finetune import finetune_cfg

    cfg = compose_cfg(["profile=smoke", "algo.optim.critic_lr=5e-4", "algo.optim.optimizer._target_=torch.optim.AdamW",
                       "algo.optim.actor_lr=1e-3", "algo.optim.alpha_lr=3e-4"])
    _, loss, _, optim, _ = make_sac(cfg.algo, make_env(cfg.env, seed=0))
    assert isinstance(optim, torch.optim.AdamW)
    assert {g["name"]: g["lr"] for g in optim.param_groups} == {"actor": 1e-3, "critic": 5e-4, "alpha": 3e-4}
    grouped = [id(p) for g in optim.param_groups for p in g["params"]]
    assert sorted(grouped) == sorted(id(p) for p in loss.parameters())  # every parameter, once
    # A fixed temperature (Tianshou's α = 0.2): no α group, log α a buffer.
    fixed = compose_cfg(["profile=smoke", "algo.loss.fixed_alpha=true", "algo.loss.alpha_init=0.2"])
    _, loss, _, optim, _ = make_sac(fixed.algo, make_env(cfg.env, seed=0))
    assert [g["name"] for g in optim.param_groups] == ["actor", "critic"]
    assert abs(loss.log_alpha.exp().item() - 0.2) < 1e-6 and not loss.log_alpha.requires_grad
    ft = finetune_cfg(compose_cfg(["profile=smoke", "finetune.lr=5e-5"]))
    assert (ft.algo.optim.actor_lr, ft.algo.optim.critic_lr, ft.algo.optim.alpha_lr) == (5e-5, 5e-5, 5e-5)
    ft = finetune_cfg(compose_cfg(["profile=smoke", "finetune.lr=5e-5", "finetune.probe.actor_lr=1e-6"]))  # the actor's own rate
    assert (ft.algo.optim.actor_lr, ft.algo.optim.critic_lr, ft.algo.optim.alpha_lr) == (1e-6, 5e-5, 5e-5)


def test_the_fine_tune_sets_its_own_n_step_target_and_the_base_keeps_td0():
    from styleshot.stages.finetune import finetune_cfg

    cfg = compose_cfg(["stage=finetune", "+lever=low_entropy_n_step"], probes=True)
    assert cfg.algo.n_steps == 1 and finetune_cfg(cfg).algo.n_steps == 10
    assert finetune_cfg(compose_cfg(["stage=finetune"])).algo.n_steps == 1


@pytest.mark.parametrize("overrides, frames", [
    ([], 50_000),                                   # Hopper SAC at quick: the base's last 50k transitions
    (["profile=paper"], 50_000),
    (["profile=smoke"], 0),                         # the smoke tests were measured with an empty buffer
    (["+lever=paper"], 0),                          # the paper's form: an empty buffer
    (["finetune.base_buffer_frames=0"], 0),
    (["env=overcooked", "algo=ppo"], 0),            # PPO keeps no replay buffer
    (["algo=ppo"], 0),
])
def test_a_hopper_sac_fine_tune_starts_its_buffer_with_the_bases_transitions_by_default(overrides, frames):
    assert compose_cfg(["stage=finetune", *overrides]).finetune.base_buffer_frames == frames


def test_two_launches_in_one_second_get_their_own_run_and_sweep_folders():
    """Hydra's default folders are to the second: two sweeps started in the same second shared a folder, so
    the second's parent-run file was read by the first's jobs (session 28). Ours are to the microsecond."""
    from hydra import compose, initialize_config_dir

    from styleshot.config import register_configs

    register_configs()
    folders = []
    for _ in range(2):
        with initialize_config_dir(str(CONF), version_base="1.3"):
            cfg = compose("config", return_hydra_config=True)
            folders.append((str(cfg.hydra.run.dir), str(cfg.hydra.sweep.dir)))
    (run_a, sweep_a), (run_b, sweep_b) = folders
    assert run_a[:len("outputs/")] == "outputs/" and sweep_a[:len("multirun/")] == "multirun/"
    assert run_a != run_b and sweep_a != sweep_b


def test_a_moved_key_or_a_probe_named_without_its_tree_gets_one_sentence(tmp_path):
    """Issue 37 moved the steering study's settings under finetune.probe and its levers under experiments/probes/:
    an old command is told the new key, or the --config-dir to add, and nothing runs."""
    assert moved_or_probe(["run", "style=smooth", "reward.credit=10"]) == (
        "reward.credit is now finetune.probe.credit: the steering study's settings moved under finetune.probe "
        "(write finetune.probe.credit=10).")
    assert moved_or_probe(["run", "finetune.keep_best=true"]).startswith("finetune.keep_best is now finetune.probe.keep_best")
    assert moved_or_probe(["run", "+lever=low_entropy"]) == (
        "lever=low_entropy is one of the steering study's probes, not a product option: add --config-dir "
        "experiments/probes/conf (from the repository's root).")
    assert moved_or_probe(["run", "--config-dir", "experiments/probes/conf", "+lever=low_entropy"]) is None
    assert moved_or_probe(["run", "+lever=paper", "finetune.probe.credit=1", "reward.alpha=0.4"]) is None
    out = run_cli(["experiment=steer_levers", "-m"], cwd=tmp_path)
    assert out.returncode == 2 and out.stderr.strip().splitlines() == [
        "error: experiment=steer_levers is one of the steering study's probes, not a product option: add "
        "--config-dir experiments/probes/conf (from the repository's root)."]
    assert not (tmp_path / "mlruns").exists() and not (tmp_path / "multirun").exists()


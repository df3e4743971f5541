"""Structured-config schemas, registered in Hydra's ConfigStore.

Each YAML option of a group starts with ``defaults: [<schema>, _self_]``, so a typo or a wrong
type fails at compose time with Hydra's message, before anything runs (the BenchMARL pattern).
Algorithm parts (`loss`, `optim`, `collector`, ...) are free-form `_target_` nodes.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any, Dict, List, Optional

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING, OmegaConf

from styleshot import StyleshotError
from styleshot.choices import ActionRegime, Exploration, RewardKind, Scoring, StyleKind

HOPPER_STYLES = ["smooth", "energy", "posture", "speed"]
OVERCOOKED_STYLES = ["selfish", "cooperative", "enjoyable", "efficient"]
POINT_STYLES = ["steady", "jittery", "gentle"]


# The stages live here, not in `styleshot.choices`: a stage's code hashes that module, so a new stage name
# would change every content key.
class Stage(StrEnum):
    pretrain = "pretrain"
    experts = "experts"
    collect = "collect"
    discriminator = "discriminator"
    finetune = "finetune"
    evaluate = "evaluate"
    learnability = "learnability"  # env=point: does SAC climb the style reward where nothing else is in the way?
    baseline = "baseline"          # a policy to compare with: baseline=bc (behaviour cloning), gail or multitask
    style_check = "style_check"    # Hopper: how the grader reads each expert and the base, in both views


@dataclass
class HopperEnvConfig:
    name: str = "hopper"
    gym_id: str = "Hopper-v5"
    styles: List[str] = field(default_factory=lambda: list(HOPPER_STYLES))
    num_envs: int = 1
    # None keeps gymnasium's own value (1000 steps, early termination on).
    max_episode_steps: Optional[int] = None
    terminate_when_unhealthy: bool = True
    gym_kwargs: Dict[str, Any] = field(default_factory=dict)
    # Reward shaping per style for the experts (styleshot.envs.hopper documents each term); a style's `gym_kwargs`
    # sets Hopper-v5's own reward weights and termination for that expert's training env.
    shaping: Dict[str, Dict[str, Any]] = field(default_factory=dict)
    # The behaviour statistic each style names (styleshot.envs.hopper.behaviour_statistics), and the
    # margins an expert owns its style by: that much better than the base on it, keeping that share of its return.
    statistics: Dict[str, str] = field(default_factory=dict)
    style_margin: float = 0.25
    expert_return_floor: float = 0.3
    # How a rollout collected or graded for style acts in its sampled view, and a styled SAC loop collects
    # (the dataset, the reward's windows, the grader, the experts' statistics): styleshot.choices.ActionRegime.
    action_regime: ActionRegime = ActionRegime.mode_noise
    regime_noise: float = 0.05  # mode_noise: the noise's standard deviation, in action units (torques in [-1, 1])
    # stage=experts: each expert held to its own statistic by a multiplier (stages.experts.ConstrainedExpert)
    # in place of the fixed shaping weights; its target is style_margin + expert_constraint_margin past the base.
    expert_constraint: bool = False
    expert_constraint_margin: float = 0.1
    expert_constraint_lr: float = 0.1     # log λ per batch, per unit of the statistic's relative miss
    expert_constraint_init: float = 0.3   # λ's start: the style term at this share of the base's env reward a step
    expert_constraint_max: float = 1000.0
    expert_constraint_return_floor: float = 0.6  # a second multiplier μ holds each episode's return above this share of the base's
    expert_constraint_floor_lr: float = 1.0      # μ per finished episode, per unit of its return's relative shortfall


@dataclass
class OvercookedEnvConfig:
    name: str = "overcooked"
    layout: str = "cramped_room"   # any layout the `overcooked` package ships
    horizon: int = 400
    styles: List[str] = field(default_factory=lambda: list(OVERCOOKED_STYLES))
    observation: str = "flat"      # flat: the lossless encoding flattened for an MLP; grid: W x H x 26
    shaping_factor: float = 1.0    # weight of the package's shaped rewards in the team reward
    num_envs: int = 1


@dataclass
class PointEnvConfig:
    """The style reward's learnability test (`styleshot.envs.point`): a point brought to the origin."""
    name: str = "point"
    styles: List[str] = field(default_factory=lambda: list(POINT_STYLES))
    episode_steps: int = 100
    num_envs: int = 1
    scripted_episodes: int = 30  # per style: half fit the reward discriminator, half the grader


@dataclass
class SACConfig:
    name: str = "sac"
    total_frames: int = MISSING
    frames_per_batch: int = MISSING
    init_random_frames: int = MISSING
    utd_ratio: float = 1.0
    gamma: float = 0.99
    n_steps: int = 1  # the critic's TD target: 1 is TD(0); n sums the next n rewards (algos.sac.n_step_transitions)
    hidden_sizes: List[int] = field(default_factory=lambda: [256, 256])
    critic_layer_norm: bool = False  # a LayerNorm after each hidden layer of the Q critics
    # The base: train this many candidates with their own seeds and keep the best on fresh episodes
    # (stages.pretrain.train_best); each candidate is a base build of its own.
    candidates: int = 1
    batch_size: int = 256
    buffer_size: int = 1_000_000
    max_grad_norm: Optional[float] = None
    learning_starts: int = 0  # frames the current policy collects (after the random ones) before the first update
    critic_warmup_frames: int = 0  # then this many frames' updates train the critics only (actor and α wait)
    # Keep the weights of the best periodic evaluation (the last weights are a candidate too) and
    # re-evaluate them on fresh episodes; never for a style fine-tune, whose goal is not the return.
    keep_best: bool = False
    loss: Any = MISSING
    target_update: Any = MISSING
    optim: Any = MISSING
    replay_buffer: Any = MISSING
    collector: Any = MISSING


@dataclass
class PPOConfig:
    name: str = "ppo"
    total_frames: int = MISSING
    frames_per_batch: int = MISSING
    epochs: int = 10
    minibatch_size: int = 64
    gamma: float = 0.99
    hidden_sizes: List[int] = field(default_factory=lambda: [64, 64])
    activation: str = "tanh"  # the actor's and critic's: tanh, or relu (a SAC actor's, for a PPO fine-tune of a SAC base)
    max_grad_norm: Optional[float] = 0.5
    anneal_lr: bool = False
    critic_warmup_frames: int = 0  # the batches of the first this many frames train the critic alone
    eval_episodes: Optional[int] = None  # episodes an evaluation plays (None: profile.eval_episodes)
    # Multi-agent envs (Overcooked): one network for all agents or one each; a critic that sees every
    # agent's observation (MAPPO) or its own (IPPO); frames over which shaped rewards fade to 0.
    share_params: bool = True
    centralised_critic: bool = True
    shaping_anneal_frames: Optional[int] = None
    loss: Any = MISSING
    value_estimator: Any = MISSING
    optim: Any = MISSING
    collector: Any = MISSING


@dataclass
class StyleConfig:
    """A target style. ``vector`` is raw; styleshot.styles L2-normalises it before use."""

    name: str = MISSING
    kind: StyleKind = MISSING
    vector: Any = None  # list of floats; `Any` so named styles can hold a lazy resolver
    demo: Optional[str] = None
    index: Optional[int] = None
    count: int = 200


@dataclass
class DiscriminatorConfig:
    name: str = MISSING
    window: int = 40
    params: Dict[str, Any] = field(default_factory=dict)


@dataclass
class LinearScheduleConfig:
    _target_: str = "styleshot.reward.schedules.LinearSchedule"
    w_min: float = 0.1
    w_max: float = 1.0
    c_min: int = 40
    c_max: int = 400


@dataclass
class ConstantScheduleConfig:
    _target_: str = "styleshot.reward.schedules.ConstantSchedule"
    w: Optional[float] = None


@dataclass
class ProfileConfig:
    name: str = MISSING
    # Per-algorithm budgets: {sac: {total_frames, frames_per_batch, init_random_frames}, ppo: {...}}
    budget: Dict[str, Dict[str, int]] = field(default_factory=dict)
    expert_frames: int = 20_000  # per style: SAC fine-tuning of the base policy on the shaped reward
    expert_jobs: int = 1  # experts built at once, each in its own process at one thread
    candidate_jobs: int = 1  # base candidates (algo.candidates) built at once, each in its own process at one thread
    expert_lr: Optional[float] = None  # every learning rate of an expert's SAC; None keeps algo.optim's
    # An expert's collector batch (its first updates wait for one batch of its own frames); None: algo's
    expert_frames_per_batch: Optional[int] = None
    expert_learning_starts: int = 0  # frames an expert collects with the base's policy before its first update
    expert_critic_warmup_frames: int = 0  # then this many frames of critic-only updates (the shaped reward's Q first)
    # An expert's SAC target entropy; None keeps algo.loss's. Lower lets its sampled actions be calmer.
    expert_target_entropy: Optional[float] = None
    trajectories_per_style: int = 50  # stage=collect: expert rollouts per style in the dataset
    # stage=finetune: {sac: {total_frames, frames_per_batch}, ppo: {...}, schedule_scale}
    finetune: Dict[str, Any] = field(default_factory=dict)
    # stage=baseline: {bc: {epochs, min_updates}, multitask: {total_frames}}
    baseline: Dict[str, Any] = field(default_factory=dict)
    eval_episodes: int = 5
    eval_every_frames: int = 0  # 0: evaluate only at the end
    checkpoint_every_batches: int = 10
    max_episode_steps: Optional[int] = None
    terminate_when_unhealthy: bool = True
    progress: bool = True
    # A graded run's (fine-tune, expert, evaluate) rollout as media/rollout.gif with its ẑ drawn on it
    # (Hopper replayed offscreen, an Overcooked grid drawing): at most video_steps steps, every video_every-th.
    video: bool = True
    video_steps: int = 300
    video_every: int = 2


@dataclass
class TrackingConfig:
    name: str = MISSING
    enabled: bool = True
    uri: Optional[str] = None
    artifact_location: Optional[str] = None
    experiment_prefix: str = "styleshot"
    # A RUNNING run built on another host whose last checkpoint (heartbeat) is older than this is dead:
    # the next job that needs it resumes it from that checkpoint.
    lease_timeout_s: float = 1800.0
    lease_poll_s: float = 15.0  # how often a job waiting for another process's build looks again
    build_wait_s: float = 86400.0  # the longest a job waits for another process's build of a key it needs
    unreachable_s: float = 120.0  # a tracking server unreachable for longer than this fails the job (FAILED run)
    lock_dir: Optional[str] = None  # the per-key file locks; null: beside an sqlite store, else ~/.cache/styleshot


@dataclass
class RewardConfig:
    alpha: float = 0.4
    env_weight: float = 1.0  # the env reward's weight in Eq. 3; 0: the style reward alone (a diagnostic)
    window: int = 40
    kind: RewardKind = RewardKind.cos2
    scoring: Scoring = Scoring.batch
    observe_style: bool = False


@dataclass
class ProbeConfig:
    """`finetune.probe`: the steering study's levers (issue 17), kept so that its results in RESULTS.md can be rerun
    (`experiments/probes/conf/lever/` sets them); no product preset uses them. The defaults are the paper's form."""
    # The style reward.
    observe_features: bool = False  # the actor also reads the window's standardised features (implies observe_style)
    observe_action: bool = False  # the actor also reads the last action taken (implies observe_style)
    normalize: bool = False  # the style term times the env reward's running mean |r| per step
    score_window: Optional[int] = None  # steps the reward scores (a GB fitted on them); None: reward.window
    # Each action's own share of its window's score added to its reward (styleshot.reward.credit): c · L · [S(W_t) −
    # S(W_t with a_t → the window's mean action)]; 0: the paper's reward.
    credit: float = 0.0
    # The fine-tune's SAC.
    target_entropy: Optional[float] = None  # the fine-tune's target entropy; None keeps algo.loss's
    actor_lr: Optional[float] = None  # the fine-tune's actor rate alone (the critics and α keep finetune.lr); None: lr
    n_steps: Optional[int] = None  # the fine-tune's n-step TD target; None keeps algo.n_steps
    base_buffer_n_steps: Optional[int] = None  # the replayed base transitions' n-step target; None: the fine-tune's own
    # The correlation ρ of the collection's exploration noise from one step to the next, an AR(1)
    # ε_t = ρ ε_{t−1} + √(1 − ρ²) ξ_t with the actor's own N(0, 1) marginal (styleshot.algos.exploration); 0: white.
    noise_correlation: float = 0.0
    # Keep the weights of the best periodic evaluation, scored on episodes of their own with the
    # reward's discriminator: the highest cos(ẑ, target) among those whose sampled and mode returns
    # both keep task_floor × the base's (none does: the highest return share).
    keep_best: bool = False
    task_floor: float = 0.9
    # The style weight under a Lagrange multiplier (styleshot.reward.constraint): each finished training episode
    # whose env return falls short of task_floor × the base's mode return (constraint_episodes episodes of
    # its own) raises λ by constraint_lr × the shortfall's share (λ ≤ constraint_max); s_w / (1 + λ).
    task_constraint: bool = False
    constraint_lr: float = 1.0
    constraint_max: float = 10.0
    constraint_episodes: int = 5


@dataclass
class PaperMethodConfig:
    """`finetune/method=paper`: the paper's fine-tune (Alg. 3): the env reward plus the style reward, nothing else."""
    name: str = "paper"


@dataclass
class AnchoredMethodConfig:
    """`finetune/method=anchored` (styleshot.algos.anchor): the target's own (observation, action) pairs in SAC's
    actor loss beside the env and style rewards, −log π(a_target | s) where the critic rates the target's action at
    least as high as the policy's (the Q filter of Nair et al. 2018, as ROT), the RL term scaled by
    q_scale / mean|Q| (TD3+BC), the BC weight under a Lagrange multiplier for a return floor."""
    name: str = "anchored"
    bc_weight: float = 1.0      # the BC term's weight beside the RL term scaled to q_scale
    q_scale: float = 2.5        # TD3+BC's α: the RL actor loss times q_scale / mean|Q(s, π(s))|
    q_filter: bool = True       # the BC term only where Q(s, a_target) >= Q(s, π(s)); false: on every pair
    batch_size: int = 256       # target pairs a gradient step
    task_floor: float = 0.9     # the return floor: each training episode's env return >= task_floor x the base's mode return
    floor_lr: float = 1.0       # mu += floor_lr x the shortfall's share of the base's return, 0 <= mu <= floor_max;
    floor_max: float = 10.0     #   the BC weight / (1 + mu)
    floor_episodes: int = 5     # the base's mode episodes that measure its return
    keep_best: bool = True      # keep the best periodic weights that keep task_floor x the base's return (both views)


@dataclass
class AdversarialMethodConfig:
    """`finetune/method=adversarial` (styleshot.reward.amp; AMP, Peng et al. 2021; DAC, Kostrikov et al. 2019): the
    style reward α · max(0, 1 − ¼(D − 1)²) of a least-squares D trained online between the target's windows and the
    policy's, on the window features, with a replay of past policy windows and a gradient penalty; every SAC
    minibatch paid by the current D; the env reward scaled by its running mean |r|; the style weight under a floor."""
    name: str = "adversarial"
    alpha: float = 1.0          # the style reward's largest value, in units of the env reward's mean |r| a step (AMP's 0.5 / 0.5 at 1)
    hidden_sizes: List[int] = field(default_factory=lambda: [256, 256])
    lr: float = 1e-4
    updates_per_batch: int = 2  # D's steps on each collected batch
    batch_size: int = 256       # windows of each side a step
    grad_penalty: float = 10.0  # the penalty on ‖∇D‖² at the target's windows; 0: none
    replay_windows: int = 20000 # past policy windows D keeps seeing
    warmup_updates: int = 500   # D's steps on the replayed base windows before the first batch (finetune.base_buffer_frames)
    task_floor: float = 0.9     # the return floor, as finetune/method=anchored's, on the style weight
    floor_lr: float = 1.0
    floor_max: float = 10.0
    floor_episodes: int = 5
    keep_best: bool = True


@dataclass
class FinetuneConfig:
    total_frames: int = MISSING
    frames_per_batch: int = MISSING
    schedule_scale: float = 1.0
    # Envs (Overcooked: games) the fine-tune's collector steps at once; env.num_envs sizes the base's training.
    num_envs: int = 1
    lr: Optional[float] = None
    # SAC: β of the KL to the starting actor in the actor's loss, × the RL term's size (styleshot.algos.trust); 0: none
    start_kl: float = 0.0
    learning_starts: int = 0  # SAC: frames collected with the base policy before the first update
    critic_warmup_frames: int = 0  # SAC: then this many frames' updates train the critics only
    # The fine-tune's algorithm (conf: the base's, ${algo.name}). `ppo` on a SAC base (Hopper): PPO from
    # the base's actor (its layers), a fresh critic fitted alone for critic_warmup_frames, at
    # profile.finetune.ppo's budget.
    algo: str = MISSING
    # SAC: seed the fine-tune's replay buffer with the last base_buffer_frames transitions of the base's
    # (from an episode start), relabeled with the style reward; 0: a fresh buffer (the paper's).
    base_buffer_frames: int = 0
    # The policy the fine-tune starts from: `base` (the base policy), or `multitask` (the multi-task policy
    # π(a | s, z) of baseline=multitask, built if missing, its z held at the target: SAC on Hopper only).
    init: str = "base"
    # How the fine-tune is steered to the style (a config group, `finetune/method=NAME`): `paper` (the paper's
    # reward alone), `anchored` (the target's pairs in the actor's loss too) or `adversarial` (an online D's reward);
    # each option has its schema above. conf/config.yaml's default is paper; conf/env/hopper.yaml makes it anchored
    # there (what measured best); only stage=finetune runs it.
    method: Any = MISSING
    probe: ProbeConfig = field(default_factory=ProbeConfig)


@dataclass
class BCConfig:
    """`baseline=bc`: behaviour cloning of the style's expert trajectories (or of one demo) with BCLoss."""
    name: str = "bc"
    from_scratch: bool = False  # false: start from the base policy's weights
    epochs: int = MISSING       # passes over the pairs (the profile's)
    batch_size: int = 256
    lr: float = 3e-4
    min_updates: int = 0        # at least this many gradient steps (one demo's few pairs take more epochs)


@dataclass
class GAILConfig:
    """`baseline=gail`: a SAC fine-tune of the base on GAIL's reward α · D(s, a), D fitted to the style's expert pairs."""
    name: str = "gail"
    hidden_sizes: List[int] = field(default_factory=lambda: [256, 256])
    lr: float = 3e-4
    updates_per_batch: int = 2   # D's steps on each collected batch (against as many expert pairs)
    warmup_updates: int = 500    # D's steps on the replayed base transitions before the fine-tune's first batch
    batch_size: int = 256        # the warm-up's minibatch
    grad_penalty: float = 10.0   # GAILLoss's gradient penalty λ; 0: none


@dataclass
class MultitaskConfig:
    """`baseline=multitask`: one SAC policy on [observation, z] for every target (stages.multitask), graded zero-shot."""
    name: str = "multitask"
    total_frames: int = MISSING   # its training frames (the profile's)
    named_share: float = 0.5      # episodes whose target is a named one (a single style or a pair); the rest Dirichlet(1)


@dataclass
class EvaluateConfig:
    policy: Optional[str] = None
    exploration: Exploration = Exploration.random
    grader: Optional[str] = None  # the grader's discriminator family; None: another than the reward's


@dataclass
class PipelineConfig:
    seed: int = 42  # seed of prerequisite stages (base policy, experts, discriminator)


@dataclass
class Config:
    env: Any = MISSING
    algo: Any = MISSING
    style: StyleConfig = MISSING
    discriminator: DiscriminatorConfig = MISSING
    schedule: Any = MISSING  # a `_target_` node: styleshot.reward.schedules.LinearSchedule or ConstantSchedule
    profile: ProfileConfig = MISSING
    tracking: TrackingConfig = MISSING
    stage: Stage = Stage.finetune
    seed: int = 42
    pipeline: PipelineConfig = field(default_factory=PipelineConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    finetune: FinetuneConfig = field(default_factory=FinetuneConfig)
    evaluate: EvaluateConfig = field(default_factory=EvaluateConfig)
    baseline: Any = None  # stage=baseline's policy: baseline=bc, gail or multitask
    resume: Optional[str] = None  # path to a training checkpoint (.pt) to resume
    device: str = "cpu"
    threads: int = 1  # torch intra-op threads; 0 keeps torch's default


def launch_dir() -> str:
    """The directory the user launched from, the same in every job of a sweep."""
    return os.environ.get("STYLESHOT_LAUNCH_DIR", os.getcwd())


def register_configs() -> None:
    from styleshot.styles import named_style_vector_or_none

    if not OmegaConf.has_resolver("launch_dir"):
        OmegaConf.register_new_resolver("launch_dir", launch_dir)
    if not OmegaConf.has_resolver("named_style_vector"):
        OmegaConf.register_new_resolver("named_style_vector", named_style_vector_or_none)
    cs = ConfigStore.instance()
    cs.store(name="config_schema", node=Config)
    cs.store(group="schema/env", name="hopper", node=HopperEnvConfig)
    cs.store(group="schema/env", name="overcooked", node=OvercookedEnvConfig)
    cs.store(group="schema/env", name="point", node=PointEnvConfig)
    cs.store(group="schema/algo", name="sac", node=SACConfig)
    cs.store(group="schema/algo", name="ppo", node=PPOConfig)
    cs.store(group="schema/style", name="style", node=StyleConfig)
    cs.store(group="schema/discriminator", name="discriminator", node=DiscriminatorConfig)
    cs.store(group="schema/schedule", name="linear", node=LinearScheduleConfig)
    cs.store(group="schema/schedule", name="constant", node=ConstantScheduleConfig)
    cs.store(group="schema/profile", name="profile", node=ProfileConfig)
    cs.store(group="schema/baseline", name="bc", node=BCConfig)
    cs.store(group="schema/baseline", name="gail", node=GAILConfig)
    cs.store(group="schema/baseline", name="multitask", node=MultitaskConfig)
    cs.store(group="schema/tracking", name="tracking", node=TrackingConfig)
    cs.store(group="schema/finetune/method", name="paper", node=PaperMethodConfig)
    cs.store(group="schema/finetune/method", name="anchored", node=AnchoredMethodConfig)
    cs.store(group="schema/finetune/method", name="adversarial", node=AdversarialMethodConfig)


def observes(cfg) -> bool:
    """Whether the fine-tune's actor and critic read `observation_style` (reward.observe_style, or the probes'
    finetune.probe.observe_features or observe_action)."""
    return bool(cfg.reward.observe_style or cfg.finetune.probe.observe_features or cfg.finetune.probe.observe_action)


def learning_rate_keys(optim_cfg) -> list[str]:
    """The learning rates of an `algo.optim` node: `lr`, or SAC's `actor_lr`, `critic_lr`, `alpha_lr`."""
    return [k for k in optim_cfg if k == "lr" or k.endswith("_lr")]


def set_learning_rates(optim_cfg, lr: float) -> None:
    """Set every learning rate of an `algo.optim` node (SAC: actor, critics, α) to `lr`, in place."""
    for key in learning_rate_keys(optim_cfg):
        optim_cfg[key] = lr


def set_sac_warm_start(algo_cfg, learning_starts: int, critic_warmup_frames: int, target_entropy=None,
                       n_steps=None) -> None:
    """A SAC warm start (an expert or a fine-tune of the base), in place: no random frames, then
    `learning_starts` frames of its own, `critic_warmup_frames` of critic-only updates, and
    `target_entropy` and `n_steps` when given (None keeps `algo`'s)."""
    if n_steps is not None:
        algo_cfg.n_steps = n_steps
    algo_cfg.init_random_frames = 0
    algo_cfg.learning_starts = learning_starts
    algo_cfg.critic_warmup_frames = critic_warmup_frames
    if target_entropy is not None:
        algo_cfg.loss.target_entropy = target_entropy


def group_option(group: str, name: str, schema):
    """The `conf/<group>/<name>.yaml` option merged onto its `schema` dataclass, outside a Hydra
    compose (a prerequisite that needs another option of a group than the job chose)."""
    from pathlib import Path

    node = OmegaConf.load(Path(__file__).resolve().parents[1] / "conf" / group / f"{name}.yaml")
    node.pop("defaults", None)
    return OmegaConf.merge(OmegaConf.structured(schema), node)


def compose(overrides: list[str]):
    """The `conf/` config for `overrides` on top of `profile=quick tracking=none` (no Hydra job)."""
    from pathlib import Path

    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir

    register_configs()
    conf = Path(__file__).resolve().parents[1] / "conf"
    with initialize_config_dir(str(conf), version_base="1.3"):
        return hydra_compose("config", overrides=["profile=quick", "tracking=none", *overrides])


def check_env_counts(cfg) -> None:
    """The base's training (env.num_envs) and the fine-tune's (finetune.num_envs) step whole numbers of
    envs (Overcooked: games), and every collector batch takes the same number of steps from each."""
    for count, batch in (("env.num_envs", "algo.frames_per_batch"), ("finetune.num_envs", "finetune.frames_per_batch")):
        n, frames = OmegaConf.select(cfg, count), OmegaConf.select(cfg, batch)
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise StyleshotError(f"{count} must be a whole number of envs above 0, got {n}.")
        if isinstance(frames, int) and frames % n:
            raise StyleshotError(f"{batch} ({frames}) must be a multiple of {count} ({n}): each batch takes "
                                 "the same number of steps from every env.")


def check_device(device: str) -> None:
    """`device` names a torch device this machine has: cpu, or cuda[:N] where CUDA is available."""
    import re

    import torch

    if not re.fullmatch(r"cpu|cuda(:\d+)?", str(device)):
        raise StyleshotError(f"device must be cpu, cuda or cuda:N, got {device!r}.")
    if device.startswith("cuda"):
        if not torch.cuda.is_available():
            raise StyleshotError(f"device={device} but this machine has no CUDA device torch can use: set device=cpu.")
        index = int(device.partition(":")[2] or 0)
        if index >= torch.cuda.device_count():
            raise StyleshotError(f"device={device} but this machine has {torch.cuda.device_count()} CUDA device(s).")


def check_learning_rates(cfg) -> None:
    """Every learning rate of `algo.optim` (`lr`, SAC's `actor_lr`, ...), `finetune.lr` and
    `profile.expert_lr`: a number above 0."""
    rates = {f"algo.optim.{k}": cfg.algo.optim[k] for k in learning_rate_keys(cfg.algo.optim)}
    if cfg.finetune.lr is not None:
        rates["finetune.lr"] = cfg.finetune.lr
    if cfg.profile.expert_lr is not None:
        rates["profile.expert_lr"] = cfg.profile.expert_lr
    for name, value in rates.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
            raise StyleshotError(f"{name} must be a number above 0, got {value!r}.")


def check_frames(cfg, keys) -> None:
    """Each of `keys` is a whole number of frames, 1 or more."""
    for name in keys:
        frames = OmegaConf.select(cfg, name)
        if isinstance(frames, bool) or not isinstance(frames, int) or frames < 1:
            raise StyleshotError(f"{name} must be a whole number of frames, 1 or more, got {frames}.")


def check_budgets(cfg) -> None:
    """The profile's and the algorithm's frame counts: the budgets and batches that train (1 or more: an untrained
    policy must never be stored as a finished build), an expert's batch, how often a loop evaluates and checkpoints,
    the frames each warm start waits, and the base's candidates and the builds run at once."""
    check_frames(cfg, ("algo.total_frames", "algo.frames_per_batch", "profile.expert_frames"))
    if cfg.profile.checkpoint_every_batches < 1:
        raise StyleshotError(f"profile.checkpoint_every_batches must be a whole number of batches, 1 or more, got "
                             f"{cfg.profile.checkpoint_every_batches}.")
    if cfg.profile.eval_every_frames < 0:
        raise StyleshotError(f"profile.eval_every_frames must be a whole number of frames, 0 (evaluate only at the end) "
                             f"or more, got {cfg.profile.eval_every_frames}.")
    counts = {"profile.expert_jobs": cfg.profile.expert_jobs, "profile.candidate_jobs": cfg.profile.candidate_jobs}
    if cfg.algo.name == "sac":
        counts["algo.candidates"] = cfg.algo.candidates
    for name, count in counts.items():
        if isinstance(count, bool) or count < 1:
            raise StyleshotError(f"{name} must be a whole number, 1 or more, got {count}.")
    batch = cfg.profile.expert_frames_per_batch
    if batch is not None and batch < 1:
        raise StyleshotError(f"profile.expert_frames_per_batch must be a whole number of frames above 0, got {batch}.")
    waits = {"profile.expert_learning_starts": cfg.profile.expert_learning_starts,
             "profile.expert_critic_warmup_frames": cfg.profile.expert_critic_warmup_frames,
             "finetune.learning_starts": cfg.finetune.learning_starts,
             "finetune.critic_warmup_frames": cfg.finetune.critic_warmup_frames}
    if cfg.algo.name == "sac":
        waits |= {"algo.learning_starts": cfg.algo.learning_starts, "algo.critic_warmup_frames": cfg.algo.critic_warmup_frames}
    for name, frames in waits.items():
        if frames < 0:
            raise StyleshotError(f"{name} must be a whole number of frames, 0 or more, got {frames}.")


def check_episodes(cfg) -> None:
    """An evaluation plays a whole number of episodes; a rollout's video has steps."""
    episodes = {"profile.eval_episodes": cfg.profile.eval_episodes}
    if cfg.algo.get("eval_episodes") is not None:
        episodes["algo.eval_episodes"] = cfg.algo.eval_episodes
    for name, count in episodes.items():
        if count < 1:
            raise StyleshotError(f"{name} must be a whole number of episodes, 1 or more, got {count}.")
    for name in ("video_steps", "video_every"):
        if cfg.profile[name] < 1:
            raise StyleshotError(f"profile.{name} must be a whole number of steps, 1 or more, got {cfg.profile[name]}.")


def check_process(cfg) -> None:
    """`threads` (torch's intra-op threads; 0 keeps torch's default) and the lease's clock: a timeout and a poll
    interval above 0, or a wait for another builder would spin."""
    if isinstance(cfg.threads, bool) or cfg.threads < 0:
        raise StyleshotError(f"threads must be a whole number of torch threads, 0 (torch's default) or more, got {cfg.threads}.")
    for name in ("lease_timeout_s", "lease_poll_s", "build_wait_s", "unreachable_s"):
        if not cfg.tracking[name] > 0:
            raise StyleshotError(f"tracking.{name} must be a number of seconds above 0, got {cfg.tracking[name]}.")


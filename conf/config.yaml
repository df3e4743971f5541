# styleshot: the defaults list. `experiment=NAME` comes last so a recipe overrides the base.
defaults:
  - config_schema
  - finetune/method: paper   # how the fine-tune is steered: paper | anchored | adversarial (env=hopper: anchored; before env, which sets it)
  - env: hopper
  - algo: sac
  - style: mix_0011
  - discriminator: granular_ball
  - schedule: linear
  - profile: quick
  - tracking: mlflow
  - baseline: null     # stage=baseline's policy: baseline=bc
  - _self_
  - optional env_algo: ${env}_${algo}   # settings of one algo on one env (env_algo/overcooked_ppo.yaml)
  - optional experiment: null
  - optional hparams_search: null

stage: finetune      # pretrain | experts | collect | discriminator | finetune | evaluate
seed: 42             # this job's seed
pipeline:
  seed: 42           # prerequisites' seed; `pipeline.seed=${seed}` gives one chain per seed
# The style reward (paper §3.2, App. E): alpha * cos(z_hat, z)^2 (kind=cos2) or 1 - ||z_hat - z|| / sqrt(d)
# (kind=distance, Alg. 3), on the last `window` steps; the discriminator is fitted on windows of the same length.
reward:
  alpha: 0.4
  env_weight: 1.0        # weight of the env reward in Eq. 3 (the paper's 1); 0: the style reward alone, a diagnostic
  window: 40
  kind: cos2
  scoring: batch         # batch: one discriminator call per collected batch (same windows as step); step: every env step
  observe_style: false   # append the running z_hat to the actor's and critic's observation
# The style fine-tune's budget (per algo, from the profile); an iteration is one collector batch.
finetune:
  algo: ${algo.name}     # the fine-tune's algorithm: the base's, or ppo on the SAC Hopper base (an on-policy fine-tune)
  total_frames: ${profile.finetune.${finetune.algo}.total_frames}
  frames_per_batch: ${profile.finetune.${finetune.algo}.frames_per_batch}
  schedule_scale: ${profile.finetune.schedule_scale}   # smoke shrinks schedule.c_min/c_max to its budget
  learning_starts: ${profile.finetune.learning_starts}  # SAC: frames the base policy collects before the first update
  critic_warmup_frames: ${profile.finetune.critic_warmup_frames}  # SAC: then the critics alone learn the new reward's Q (PPO on a SAC base: its fresh critic)
  lr: null               # null keeps algo.optim's learning rates; a number sets them all (Table 4 sweeps it)
  start_kl: 0.0          # SAC: β · |RL term| · KL(π_start ‖ π) in the actor's loss, so the gait stays near the base's (0: none)
  base_buffer_frames: 0  # SAC: the fine-tune's buffer starts with the base's last N transitions, relabeled with the style reward (0: empty)
  # The steering study's levers (issue 17; experiments/probes/conf/lever/ sets them), at the paper's form.
  probe:
    observe_features: false   # also append the window's standardised features after z_hat (implies observe_style)
    observe_action: false  # also append the last action taken, after z_hat and any features (implies observe_style)
    normalize: false       # true: the style term times the env reward's running mean |r| per step (alpha: its largest share)
    score_window: null     # steps the reward scores, with a reward GB fitted on windows that long; null: window (the grader keeps window)
    credit: 0.0            # each action's own share of its window's score added to its reward (styleshot.reward.credit), times this; 0: the paper's
    n_steps: null            # SAC: the fine-tune's n-step TD target; null keeps algo.n_steps
    noise_correlation: 0.0   # SAC: the exploration noise's AR(1) correlation from one step to the next; 0: white
    target_entropy: null   # SAC: null keeps algo.loss.target_entropy; lower lets sampled actions be calmer
    actor_lr: null         # SAC: the actor's rate alone (the critics and α keep finetune.lr); null: finetune.lr
    keep_best: false       # SAC or PPO: keep the best periodic evaluation's weights: the highest cos(ẑ, target) under the reward's
    task_floor: 0.9        #   discriminator among those keeping task_floor × the base's return (sampled and mode), on their own episodes
    task_constraint: false # the style weight / (1 + λ), λ a Lagrange multiplier for "each training episode's return >= task_floor × the base's mode return"
    constraint_lr: 1.0     #   λ += constraint_lr × the episode's shortfall as a share of the base's return (negative above the floor), 0 <= λ
    constraint_max: 10.0   #   <= constraint_max
    constraint_episodes: 5 #   the base's mode episodes that measure its return (episodes of their own)
    base_buffer_n_steps: null  # the replayed base transitions' n-step TD target (1: one-step, as their n-step returns follow the base's actions, not the fine-tune's); null: the fine-tune's n_steps
evaluate:
  policy: null           # stage=evaluate: the policy.pt / checkpoint.pt to grade
  exploration: random    # how graded rollouts act: sampled actions, as the experts' dataset was collected; or deterministic (the mode)
  grader: null           # the grader's family (a discriminator option); null: another family than the reward's
resume: null         # path to a checkpoint .pt written by a previous run
device: cpu
threads: 1            # torch intra-op threads (1: small MLPs gain nothing from more, and oversubscribed cores cost 10x); 0 = torch default

hydra:
  # Hydra's default folders to the microsecond (its default is to the second): two runs or sweeps started in the
  # same second would share a folder, its checkpoint.pt and its sweep's parent-run file, so the jobs of one sweep
  # were filed under the other's parent run.
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S-%f}
  sweep:
    dir: multirun/${now:%Y-%m-%d}/${now:%H-%M-%S-%f}
  job:
    config:
      override_dirname:
        exclude_keys: [seed]
  callbacks:
    mlflow_sweep:
      _target_: styleshot.store.tracking.SweepCallback

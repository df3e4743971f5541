# @package _global_
# The steering-reward issue (17), item 3: each lever against the paper's form, single styles on Hopper.
# A lever is a preset of conf/lever/ (paper, control) or a probe of experiments/probes/conf/lever/ (low_entropy, low_entropy_control, low_entropy_short_window, style_alone,
# n_step, low_entropy_n_step, low_entropy_n_step_control, low_entropy_n_step_select(_control), low_entropy_n_step_constrained,
# low_entropy_n_step_replay(_control), low_entropy_n_step_replay_td0(_control), low_entropy_replay(_control), low_entropy_replay_observe_action(_control), ppo,
# ppo_control, normalize, short_window, observe_style, observe_features, observe_action); a lever has steered only by its margin
# over its control (control, or low_entropy_control for the entropy lever).
#   python -m styleshot.run --config-dir experiments/probes/conf experiment=steer_levers -m [profile=quick hydra/launcher=joblib hydra.launcher.n_jobs=2 threads=1]
#   python -m styleshot.report
defaults:
  - override /finetune/method: paper   # the paper's reward under study (each lever names its own too)
stage: finetune
hydra:
  sweeper:
    params:
      +lever: paper,control,low_entropy,low_entropy_control,low_entropy_short_window,style_alone,normalize,short_window,observe_style,observe_features,observe_action,n_step,low_entropy_n_step,low_entropy_n_step_control,low_entropy_n_step_select,low_entropy_n_step_select_control,low_entropy_n_step_constrained,low_entropy_n_step_replay,low_entropy_n_step_replay_control,low_entropy_replay,low_entropy_replay_control,low_entropy_replay_observe_action,low_entropy_replay_observe_action_control,low_entropy_n_step_replay_td0,low_entropy_n_step_replay_td0_control,replay_correlated_noise,replay_correlated_noise_control,replay_credit,replay_credit_control,ppo,ppo_control
      style: smooth,energy
      seed: 42

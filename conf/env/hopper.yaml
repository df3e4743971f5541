# MuJoCo Hopper-v5 (gymnasium). `styles` orders the dimensions of every style vector.
defaults:
  - /schema/env/hopper@_here_
  - override /finetune/method@_global_.finetune.method: anchored   # what measures best here (RESULTS.md, Personalisation methods)
  - _self_

name: hopper
gym_id: Hopper-v5
styles: [smooth, energy, posture, speed]
num_envs: 1
# Episode limits come from the profile (smoke turns early termination off so 40-step windows exist).
max_episode_steps: ${profile.max_episode_steps}
terminate_when_unhealthy: ${profile.terminate_when_unhealthy}
gym_kwargs: {}
# Reward shaping that trains one expert per style (paper App. B / C.2); see styleshot/envs/hopper.py. A style's
# gym_kwargs are Hopper-v5's own arguments for that expert's training env (graded rollouts play plain v5).
# Chosen at quick, seed 42, mode_noise (experiments/decisions.md, "Hopper style shapings"): smooth, energy and
# posture own their statistic by the margin; speed leads it without the margin. `frames_scale` multiplies a style's
# expert budget (profile.expert_frames).
shaping:
  smooth: {weight: 8.0, power: 2}  # - w sum |a_t - a_{t-1}|^power (at 6 the energy expert changed its action less; at 12 it fell)
  energy: {weight: 3.0}            # - w ||a_t||^2 (Hopper's own ctrl cost is 1e-3; at 2 smooth's torques were as small)
  posture:                         # + w max(0, 1 - |angle| / scale) - w_h |z - target|, inside a narrower healthy angle, twice the budget
    {angle_weight: 2.0, angle_scale: 0.1, height_weight: 0.0, target_height: 1.45,
     gym_kwargs: {healthy_angle_range: [-0.15, 0.15]}, frames_scale: 2.0}
  speed: {weight: 1.0, gym_kwargs: {healthy_reward: 0.0}}  # + w x_velocity (forward reward doubled), no alive bonus
# The behaviour each style names, measured on every graded rollout (eval/stats/<statistic>, both views), and
# what an expert must show to own its style (stage=experts): the best of the four on its statistic,
# at least style_margin better than the base (<= 0.75 x, or >= 1.25 x for speed), at >= expert_return_floor x its return.
statistics: {smooth: action_change, energy: energy, posture: abs_angle, speed: x_vel}
style_margin: 0.25
expert_return_floor: 0.3
# How every rollout collected or graded for style acts in its sampled view, and how a styled SAC loop (a
# fine-tune, GAIL, the multi-task policy) collects: mode_noise (the default: its mode plus i.i.d. Gaussian noise of
# regime_noise, clipped to [-1, 1], the same noise for every policy; it passes the regime's checks) or policy (its own
# draws, the paper's; the fine-tune tables of experiments/RESULTS.md before issue 38). The mode view is the mode in
# both. The base and the shaped experts train on their own draws.
action_regime: mode_noise
regime_noise: 0.05
# stage=experts with expert_constraint=true: each expert is SAC on env reward + λ / (1 + μ) × a bonus for its own
# statistic (exp(-stat / base's) for the lower-is-more three, ẋ / base's for speed), λ raised while a batch's statistic
# misses a target style_margin + expert_constraint_margin past the base's, μ while its episodes end below
# expert_constraint_return_floor × the base's return.
expert_constraint: false
expert_constraint_margin: 0.1
expert_constraint_lr: 0.1
expert_constraint_init: 0.3
expert_constraint_max: 1000.0
expert_constraint_return_floor: 0.6
expert_constraint_floor_lr: 1.0

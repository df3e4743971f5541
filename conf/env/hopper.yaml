# MuJoCo Hopper-v5 (gymnasium). `styles` orders the dimensions of every style vector.
defaults:
  - /schema/env/hopper@_here_
  - _self_

name: hopper
gym_id: Hopper-v5
styles: [smooth, energy, posture, speed]
num_envs: 1
# Episode limits come from the profile (smoke turns early termination off so 40-step windows exist).
max_episode_steps: ${profile.max_episode_steps}
terminate_when_unhealthy: ${profile.terminate_when_unhealthy}
gym_kwargs: {}
# Reward shaping that trains one expert per style (paper App. B / C.2); see styleshot/envs/hopper.py.
shaping:
# Chosen on the quick base (experiments/RESULTS.md, "Experts", V2): stronger weights collapse the task.
  smooth: {weight: 3.0}          # - w ||a_t - a_{t-1}||^2 (at 1, the energy expert's action change was lower)
  energy: {weight: 1.0}          # - w ||a_t||^2 (Hopper's own ctrl cost is 1e-3)
  posture: {angle_weight: 1.0, angle_scale: 0.2, height_weight: 1.0, target_height: 1.45}   # a torso above the others'
  speed: {weight: 1.0}           # + w x_velocity, doubling Hopper's forward reward
# The behaviour each style names, measured on every graded rollout (eval/stats/<statistic>, both views), and
# what an expert must show to own its style (stage=experts): the best of the four on its statistic,
# at least style_margin better than the base (<= 0.75 x, or >= 1.25 x for speed), at >= expert_return_floor x its return.
statistics: {smooth: action_change, energy: energy, posture: abs_angle, speed: x_vel}
style_margin: 0.25
expert_return_floor: 0.3
# How every rollout collected or graded for style acts in its sampled view, and how a styled SAC loop (a
# fine-tune, GAIL, the multi-task policy) collects: policy (its own draws, the paper's) or mode_noise (its mode
# plus i.i.d. Gaussian noise of regime_noise, clipped to [-1, 1]: the same noise for every policy). The mode view is
# the mode in both. The base and the shaped experts train on their own draws.
action_regime: policy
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

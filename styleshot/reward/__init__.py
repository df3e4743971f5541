"""The style reward, in one package.

- `transform`: `StyleReward`, the TorchRL transform that scores the last L (observation, action) pairs;
- `training`: `StyleTraining` (the transform, the schedule and Eq. 3's `mix`), `mix_rewards`;
- `schedules`: the style weight s_w(c); `credit`: each action's own share of its window's score;
- `constraint`: the style weight under a Lagrange multiplier for a return floor;
- `adversarial`: GAIL's reward; `conditioned`: the multi-task policy's reward toward a target per episode;
- `build`: `build_style_training`, the one place a stage asks for its style training.
"""

# The style reward's learnability test (styleshot/envs/point.py): a point on a line brought to the
# origin, reward 1 - |x| per step; observation [x, previous action]; three scripted styles.
# It runs stage=learnability only: `python -m styleshot.run experiment=learnability`.
defaults:
  - /schema/env/point@_here_
  - _self_

name: point
styles: [steady, jittery, gentle]
episode_steps: 100
num_envs: 1
scripted_episodes: 30   # per style: half fit the reward discriminator, half the grader

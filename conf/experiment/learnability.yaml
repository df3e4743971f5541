# @package _global_
# Can SAC climb the style reward where nothing else is in the way? (the steering-reward issue, item 1)
# `python -m styleshot.run experiment=learnability`: the base SAC policy of the point env, then a fine-tune
# toward the jittery style at the paper's alpha, graded by a discriminator of another family.
defaults:
  - override /env: point
  - override /style: vector
stage: learnability
style:
  vector: [0, 1, 0]            # steady, jittery, gentle

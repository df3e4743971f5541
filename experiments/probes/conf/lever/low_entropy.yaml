# @package _global_
# The paper's reward, with a SAC target entropy of -3|A| (the base's -|A|): calmer sampled actions.
defaults: [paper]
finetune: {probe: {target_entropy: -9.0}}

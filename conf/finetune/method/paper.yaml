# The paper's fine-tune (Alg. 3): the env reward plus alpha x the style reward, nothing else in the loss.
defaults:
  - /schema/finetune/method/paper@_here_
  - _self_

name: paper

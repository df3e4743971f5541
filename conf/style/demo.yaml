# One demonstration: style.demo=PATH (one trajectory); z_target is inferred by the discriminator.
defaults:
  - /schema/style/style@_here_
  - _self_

name: demo
kind: demo
demo: ???

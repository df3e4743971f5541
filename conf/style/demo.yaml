# One demonstration: style.demo=PATH (one trajectory); z_target is inferred by the discriminator.
defaults:
  - style_schema
  - _self_

name: demo
kind: demo
demo: ???

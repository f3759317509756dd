# The SMD system's default initial condition.
defaults:
  - smd_fig4_1
  - _self_

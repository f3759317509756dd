# The matrices system's default initial condition: released at rest in its first mode.
defaults:
  - matrices_mode
  - _self_

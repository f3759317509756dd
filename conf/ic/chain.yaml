# The chain system's default initial condition: released at rest in its first mode.
defaults:
  - chain_mode
  - _self_

# Shear frame grid: 10 s (31 first-mode periods), T = 0.005 s.
defaults:
  - sim_schema
  - _self_
horizon: 10.0   # [s]
samples: 2001

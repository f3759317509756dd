# BEAM2.M's grid: 0 to 4 s in 6000 steps (6001 samples).
defaults:
  - sim_schema
  - _self_
horizon: 4.0
samples: 6001

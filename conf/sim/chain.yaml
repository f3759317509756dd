# Chain grid: 30 s in 3000 steps (T = 0.01 s, the period of the sampled loops). A
# 3-mass chain of 1 kg and 1 N/m has its lowest mode at 0.07 Hz (a 14 s period).
defaults:
  - sim_schema
  - _self_
horizon: 30.0   # [s]
samples: 3001

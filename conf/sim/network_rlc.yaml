# RLC grid: 20 ms (3.2 periods, the energy down by e^-20), T = 50 us.
defaults:
  - sim_schema
  - _self_
horizon: 0.02   # [s]
samples: 401

# RLC grid: 20 ms (2.8 damped periods of 7.3 ms, the energy down by e^-20), T = 50 us.
defaults:
  - sim_schema
  - _self_
horizon: 0.02   # [s]
samples: 401

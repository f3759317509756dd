# Network chain grid: 30 s in 3000 steps, as system=chain.
defaults:
  - sim_schema
  - _self_
horizon: 30.0   # [s]
samples: 3001

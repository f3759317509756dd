# Thesis SMD grid: 4 s, 501 samples (section 4.1).
defaults:
  - sim_schema
  - _self_
horizon: 4.0   # [s]
samples: 501

# Matrix-model grid: 30 s in 3000 steps (T = 0.01 s, the period of the sampled loops);
# choose sim.horizon and sim.samples for your model's frequencies.
defaults:
  - sim_schema
  - _self_
horizon: 30.0   # [s]
samples: 3001

# Piezo shunt grid: 0.5 s (52 periods at 103 Hz), T = 0.25 ms.
defaults:
  - sim_schema
  - _self_
horizon: 0.5   # [s]
samples: 2001

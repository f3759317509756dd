# Network grid (the SMD of conf/system/network.yaml): 4 s, 501 samples, as system=smd.
defaults:
  - sim_schema
  - _self_
horizon: 4.0   # [s]
samples: 501

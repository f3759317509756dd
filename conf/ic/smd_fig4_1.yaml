# Thesis Fig. 4.1 as its text lists the conditions: x = 0.1 m, v = 0 m/s (0.005 J).
defaults:
  - smd_ic_schema
  - _self_
name: smd_fig4_1
x0: [0.1, 0.0]   # [position_m, velocity_m_per_s]

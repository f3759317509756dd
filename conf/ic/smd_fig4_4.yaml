# The other thesis case, ENERGY1A.M's X = [-1; -1/2]: x = -1 m, v = -0.5 m/s.
defaults:
  - smd_ic_schema
  - _self_
name: smd_fig4_4
x0: [-1.0, -0.5]   # [position_m, velocity_m_per_s]

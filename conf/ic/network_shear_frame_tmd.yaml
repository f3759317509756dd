# The shear frame released at rest in its first mode shape (top floor 10 mm, floor 1
# 6.18 mm), the TMD moving with the top floor (kd undeformed).
defaults:
  - network_ic_schema
  - _self_
name: network_shear_frame_tmd
initial: {k1: 0.00618, k2: 0.00382}   # storey drifts [m]

# Discrete LQR on the ZOH plant, as ENERGY1A.M: Q = I (q: null), R = r.
defaults:
  - controller_schema
  - _self_
design: dlqr
q: null
r: 1.0

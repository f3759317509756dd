# Continuous LQR, continuous loop (no sampling of the force).
defaults:
  - controller_schema
  - _self_
design: lqr
q: null
r: 1.0

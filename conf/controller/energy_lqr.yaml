# LQR weighting the stored energy: x^T Q x = kinetic + potential energy
# (Q = 1/2 diag(K, M), thesis section 3.1), derived from the model's storage.
# discrete: true designs it as dlqr on the ZOH plant (the thesis' loop).
defaults:
  - controller_schema
  - _self_
design: energy_lqr
r: 1.0
discrete: true

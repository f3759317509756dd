# @package _global_
# Thesis Fig. 4.4: the same loop as Fig. 4.1 from ENERGY1A.M's initial state
# (x = -1 m, v = -0.5 m/s): power flows into the source at first, then out of it.
defaults:
  - override /system: smd
  - override /controller: dlqr
  - override /ic: smd_fig4_4
  - override /sim: smd
experiment: fig4_4
system:
  zeta: 0.15

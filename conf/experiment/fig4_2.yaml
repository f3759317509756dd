# @package _global_
# Thesis Fig. 4.2: no damping (zeta = 0). The force source has to remove all of the
# initial energy; the exact whole-transient total of the source is -W0.
defaults:
  - override /system: smd
  - override /controller: dlqr
  - override /ic: smd_fig4_1
  - override /sim: smd
experiment: fig4_2
system:
  zeta: 0.0

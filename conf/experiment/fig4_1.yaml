# @package _global_
# Thesis Fig. 4.1: power and energy of the damper and the force source, dlqr (Q = I,
# R = 1), zeta = 0.15, from x = 0.1 m at rest (initial energy 0.005 J). Shows the damper
# and the source sharing the initial energy, the source absorbing most of it.
defaults:
  - override /system: smd
  - override /controller: dlqr
  - override /ic: smd_fig4_1
  - override /sim: smd
experiment: fig4_1
system:
  zeta: 0.15

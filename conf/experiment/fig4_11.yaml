# @package _global_
# Thesis Fig. 4.11: closed-loop modal displacements from BEAM2.M's r1 = 0.025 m; the
# first mode settles (5 %) in 3.363 s against 3.958 s open loop.
defaults:
  - override /system: bpe
  - override /controller: none
  - override /ic: bpe_beam2
  - override /sim: bpe
experiment: fig4_11

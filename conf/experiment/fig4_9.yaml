# @package _global_
# Thesis Fig. 4.9: open-loop modal displacements from BEAM2.M's r1 = 0.025 m; the first
# mode dominates and settles (5 %) in 3.958 s.
defaults:
  - override /system: bpe
  - override /controller: none
  - override /ic: bpe_beam2
  - override /sim: bpe
experiment: fig4_9
system:
  loop: open

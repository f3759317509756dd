# @package _global_
# Thesis Fig. 4.14: total op-amp power (R_i + R_o - source, variable-source model); its
# peak (thesis: about 0.83 W) exceeds the 741's 0.57 W rating, so the run's status says
# rating_exceeded.
defaults:
  - override /system: bpe
  - override /controller: none
  - override /ic: bpe_section4_2
  - override /sim: bpe
experiment: fig4_14

# @package _global_
# Thesis Fig. 4.12: power and energy of the op-amp's internal source (variable-source
# model): power flows into and out of it; over the transient it supplies energy.
defaults:
  - override /system: bpe
  - override /controller: none
  - override /ic: bpe_section4_2
  - override /sim: bpe
experiment: fig4_12

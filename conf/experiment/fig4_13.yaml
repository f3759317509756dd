# @package _global_
# Thesis Fig. 4.13: power and energy of the op-amp output resistor R_o.
defaults:
  - override /system: bpe
  - override /controller: none
  - override /ic: bpe_section4_2
  - override /sim: bpe
experiment: fig4_13

# @package _global_
# Thesis Fig. 4.10: total energy transfer in the closed-loop BPE system (N = -5):
# stored energy against the energy that has left through damping and resistors, mirror
# images.
defaults:
  - override /system: bpe
  - override /controller: none
  - override /ic: bpe_section4_2
  - override /sim: bpe
experiment: fig4_10

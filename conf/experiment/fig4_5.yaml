# @package _global_
# Thesis Fig. 4.5: energy transfer in the open-loop BPE system (electrodes shorted,
# BEAM2O.M). The initial energy (0.0494 J at section 4.2's amplitude) leaves through
# the beam's modal damping alone.
defaults:
  - override /system: bpe
  - override /controller: none
  - override /ic: bpe_section4_2
  - override /sim: bpe
experiment: fig4_5
system:
  loop: open

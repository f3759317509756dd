# @package _global_
# Thesis Fig. 4.6: power flow in the open-loop BPE system: the damping power oscillates
# at about 30 Hz (twice the first mode), which is why the thesis needed 6000 steps.
defaults:
  - override /system: bpe
  - override /controller: none
  - override /ic: bpe_section4_2
  - override /sim: bpe
experiment: fig4_6
system:
  loop: open

# @package _global_
# Thesis Fig. 4.15: total op-amp power with the constant-source model, P = 2 Vcc Iq +
# Vcc |i| - v i (Vcc: BEAM4.M's peak output voltage, Iq = 1e-6 A), on the same loop;
# the run reports its dissipation ratio to the variable-source model.
defaults:
  - override /system: bpe
  - override /controller: none
  - override /ic: bpe_section4_2
  - override /sim: bpe
  - override /system/opamp: constant_source
experiment: fig4_15

# @package _global_
# Supply analysis of the thesis' BPE closed loop (N = -5, section 4.2's initial state):
# external energy of the op-amp's source with and without a buffer (unbounded, 81 %
# round trip), the smallest buffer, the peak external power; the constant-source model's
# rails analysed beside it. Run it with each op-amp model:
#   python -m pipeline +experiment=supply_bpe system/opamp=variable_source
#   python -m pipeline +experiment=supply_bpe system/opamp=constant_source
defaults:
  - override /system: bpe
  - override /controller: none
  - override /ic: bpe_section4_2
  - override /sim: bpe
experiment: supply_bpe
recording:
  enabled: false
supply:
  enabled: true
  efficiency: 0.81

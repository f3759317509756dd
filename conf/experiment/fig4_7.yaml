# @package _global_
# Thesis Figs. 4.7 and 4.8 (and B.1): the default study, the thesis' closed loop at
# N = -5, with its root locus over the turns ratio N (system.stages.root_locus, off in
# other runs: 292 eigenvalue problems of the loop's size). The figures read its
# root_locus, open_loop_poles and mode_shapes tables.
#   python -m pipeline experiment=fig4_7 && python -m analysis.figures fig4_7 fig4_8
defaults:
  - override /system: bpe
  - override /controller: none
  - override /ic: bpe_section4_2
  - override /sim: bpe
experiment: fig4_7
system:
  stages:
    root_locus: true

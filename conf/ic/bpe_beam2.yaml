# BEAM2.M's initial state: first modal displacement r1 = 0.025 m (tip 5 cm), all else
# at rest. The settling times of section 4.2 (3.958 s open, 3.363 s closed) are these.
defaults:
  - bpe_ic_schema
  - _self_
name: bpe_beam2
modal_displacement: [0.025]

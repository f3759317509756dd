# The BPE system's default initial condition.
defaults:
  - bpe_section4_2
  - _self_

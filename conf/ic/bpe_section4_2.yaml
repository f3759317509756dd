# The amplitude of section 4.2's energy figures (reading note 4): a 2.5 cm tip
# displacement on the first mode (r1 = 0.0125 m), initial energy 0.0494 J.
defaults:
  - bpe_ic_schema
  - _self_
name: bpe_section4_2
tip_displacement: 0.025   # [m]

# The system's usual design: dlqr (Q = I, R = 1) for the SMD; none for the BPE, whose
# feedback is the charge-amplifier circuit inside the model.
defaults:
  - controller_schema
  - _self_
design: auto
q: null
r: 1.0

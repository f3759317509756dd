# Direct velocity feedback, u = -g v at each input (pipeline/control/designs/dvf.py):
# each actuator acts as a damper of g [N s/m] to the ground at its own mass.
defaults:
  - controller_schema
  - _self_
design: dvf
# One number for every input, or one per input (controller.gain=[1.0,0.5]) [N s/m].
gain: 1.0
# true: the velocity sampled each period, the force held (zero-order hold), as dlqr and
# place; false: a continuous loop (the closed loop is the structure with added dampers).
discrete: true

# Fig. 3.5 "black box" model (BEAM4.M): P = 2 Vcc Iq + Vcc |i| - v i.
# vcc, iq and the 741's power_rating are variable_source.yaml's: both models describe
# the same op-amp, so its data live in one file and only the model named first differs.
# (vcc: auto is BEAM4.M's peak output voltage; iq: BEAM4.M's 1e-6 A, the text gives
# 1.7 mA for the 741: system.opamp.iq=1.7e-3, reading note 6.)
defaults:
  - variable_source
  - _self_
model: constant_source

# Fig. 3.5 "black box" model (BEAM4.M): P = 2 Vcc Iq + Vcc |i| - v i.
# vcc: auto is BEAM4.M's peak output voltage; iq: BEAM4.M's 1e-6 A (the text gives
# 1.7 mA for the 741: system.opamp.iq=1.7e-3, reading note 6).
model: constant_source
vcc: auto
iq: 1.0e-6
power_rating: 0.57

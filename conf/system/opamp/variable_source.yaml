# Fig. 3.4 model (BEAM3.M): internal source -k v2 behind R_o, input resistance R_i.
# Both op-amp models are evaluated on every run; this names the one the run reports first.
# The 741's data below are the only copy: constant_source.yaml takes them from here.
model: variable_source
vcc: auto          # for the constant-source figures beside it
iq: 1.0e-6         # [A]
power_rating: 0.57 # [W] (741)

# Table 4.1 charge amplifier (741 op-amp) and BEAM2.M's transformer ratio.
k: 200000.0      # open-loop gain [-]
r_i: 2.0e6       # input resistance [ohm]
r_o: 75.0        # output resistance [ohm]
c_f: 1.0e-6      # feedback capacitance [F]
r_f: 1.0e5       # feedback resistance [ohm]
n_ratio: -5.0    # transformer turns ratio N [-]
sensor: pair2
actuator: pair1
open_patches: []

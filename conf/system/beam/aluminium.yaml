# Table 3.1 / BEAM1.M: 12 in x 1 in x 1/16 in aluminium.
length: 0.3048        # [m] (12 in)
width: 0.0254         # [m] (1 in)
thickness: 0.0015875  # [m] (1/16 in)
density: 2768.256     # [kg/m^3] (0.1 lb/in^3)
modulus: 7.10185e10   # [Pa] (BEAM1.M: 1.4832e9 / 12^2 * 6895)
poisson: 0.334
# The modulus the beam bends with: thesis (BEAM1.M's E(1-nu-nu^2-nu^3)/((1+nu)(1-2nu)), 1.168 E
# at this poisson) | euler_bernoulli (E) | plane_strain (E/(1-nu^2)). docs/thesis.md "Reading the thesis".
bending_modulus: thesis

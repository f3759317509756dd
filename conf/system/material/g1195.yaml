# G-1195 piezoceramic (Table 3.1, BEAM1.M).
density: 7600.0          # [kg/m^3]
poisson: 0.4
modulus_x: 5.292e10      # [Pa]
modulus_y: 4.8e10        # [Pa]
d31: 1.8e-10             # [m/V]
d32: 1.8e-10             # [m/V]
d33: 3.6e-10             # [m/V]
relative_permittivity: 1700.0
voltage_limit_per_thickness: 78740.157  # [V/m]: 2 V per 0.001 in (section 4.2)

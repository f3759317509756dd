# Beam-piezoelectrics-electronics system (thesis section 3.2, BEAM1.M/BEAM2.M): a
# cantilevered aluminium beam with two G-1195 pairs, the sensor pair fed back to the
# actuator pair through the op-amp charge amplifier and an ideal transformer N.
# Data groups beneath: system/beam, system/patches, system/material, system/circuit,
# system/opamp (e.g. system/opamp=constant_source, system.circuit.n_ratio=-10).
defaults:
  - bpe_schema
  - beam: aluminium
  - patches: thesis
  - material: g1195
  - circuit: charge_amp
  - opamp: variable_source
  - _self_
loop: closed            # closed | open (electrodes shorted, BEAM2O.M)
n_modes: 4
stiffness_form: thesis  # thesis (BEAM1.M as published) | rayleigh_ritz (section 3.2.1 integral)
zeta: 0.01              # modal damping ratio [-]
quadrature_points: null # Gauss-Legendre points per segment (null: max(64, 4 n_modes))

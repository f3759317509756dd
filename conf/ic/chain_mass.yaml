# One mass displaced, every other mass at 0, all released at rest.
defaults:
  - chain_ic_schema
  - _self_
name: chain_mass
mass: 1              # the displaced mass, 1 to the number of masses
displacement: 0.1    # [m]

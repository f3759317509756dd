# Released at rest in an undamped mode shape of the chain's M and K (mode 1: the lowest
# frequency), scaled so that its largest displacement is the amplitude.
defaults:
  - chain_ic_schema
  - _self_
name: chain_mode
mode: 1          # mode number, 1 to the number of masses
amplitude: 0.1   # largest displacement of the mode shape [m]

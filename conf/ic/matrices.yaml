# The matrices system's default initial condition: released at rest in an undamped mode
# shape of the file's M and K (mode 1: the lowest frequency), scaled so that its largest
# displacement is the amplitude. Or the whole physical state: ic.mode=null ic.x0=[x..., v...].
defaults:
  - matrices_ic_schema
  - _self_
name: matrices
mode: 1          # mode number, 1 to the number of (retained) modes
amplitude: 0.1   # largest displacement of the mode shape [m]
x0: null         # [x_1 .. x_n, v_1 .. v_n]: 2 n_dof values (with mode=null)

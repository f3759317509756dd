# A structure of your own from its matrices, M x'' + C x' + K x = B u (pipeline/systems/matrices.py;
# docs/own-structure.md "Your own structure from matrices"). Give system.file: an .npz or .mat file holding
# M, K, B (and optionally C, dof_names, input_names), a folder of M.mtx, K.mtx, B.mtx (C.mtx),
# or {M: m.mtx, K: k.mtx, B: b.mtx}. Damping: exactly one of the file's C, zeta, rayleigh.
defaults:
  - matrices_schema
  - _self_
file: ???            # the model file (required)
zeta: null           # modal damping ratio [-]: one value, or a list of one per (retained) mode
rayleigh: null       # [alpha 1/s, beta s]: C = alpha M + beta K
n_modes: null        # keep the lowest n_modes modes (modal coordinates); null: every DOF
dof_names: null      # one name per DOF (default: the file's dof_names, else 1..n_dof)
input_names: null    # one name per column of B (default: the file's input_names, else 1..n_inputs)
patch_names: null    # one name per column of the file's Theta (default: the file's patch_names, else 1..)
patches: null        # piezo patches (file arrays Theta [N/V], Cp [F]): {name: {connection: shorted|open|shunt|driven, r: ohm, l: H}}

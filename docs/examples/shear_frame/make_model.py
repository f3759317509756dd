"""Write the worked example's model: a three-storey shear frame with an active mass
driver (AMD) on its top floor, as ``M x'' + C x' + K x = B u`` for ``system=matrices``.

DOFs (displacements relative to the ground [m]): ``floor1``, ``floor2``, ``floor3`` and
``amd``, the driver's moving mass. Storey ``i`` is a spring ``k_i`` and a damper ``c_i``
between floor ``i - 1`` (the ground for ``i = 1``) and floor ``i``; the AMD rides on the top
floor on a soft spring ``k_a`` and damper ``c_a``, and its actuator pushes the AMD mass
and the top floor apart with the force ``u`` [N]: ``B = [0, 0, -1, 1]^T``.

    python docs/examples/shear_frame/make_model.py                 # docs/examples/shear_frame/shear_frame.npz
    python docs/examples/shear_frame/make_model.py /tmp/frame.npz  # anywhere else

The numbers are a laboratory-scale frame: 1000 kg floors, storey stiffnesses of
1.2, 1.0 and 0.8 MN/m and storey dampers of 1 kN s/m, and an AMD of 60 kg (2 % of the
frame's mass) on a soft bearing. Undamped modes: 0.79 Hz (the AMD on its bearing), then
the frame's at 2.3, 6.1 and 8.9 Hz (damping ratios of 2 to 8 %).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

#: Floor masses [kg], storey stiffnesses [N/m] and storey dampers [N s/m], bottom to top.
FLOOR_MASS = (1000.0, 1000.0, 1000.0)
STOREY_STIFFNESS = (1.2e6, 1.0e6, 0.8e6)
STOREY_DAMPING = (1.0e3, 1.0e3, 1.0e3)

#: The active mass driver: its mass [kg], and its bearing's spring [N/m] and damper [N s/m].
AMD_MASS, AMD_STIFFNESS, AMD_DAMPING = 60.0, 1.5e3, 50.0


def chain_matrix(links: list[float]) -> np.ndarray:
    """The matrix of springs (or dampers) ``links`` joining ground, DOF 1, DOF 2, ... in a
    line: ``links[0]`` to the ground, ``links[i]`` between DOFs ``i`` and ``i + 1``."""
    n = len(links)
    mat = np.zeros((n, n))
    for i, value in enumerate(links):
        mat[i, i] += value
        if i > 0:
            mat[i - 1, i - 1] += value
            mat[i - 1, i] -= value
            mat[i, i - 1] -= value
    return mat


def shear_frame_with_amd() -> dict[str, np.ndarray]:
    """The arrays ``system=matrices`` reads: ``M``, ``K``, ``C``, ``B`` and the names."""
    return {
        "M": np.diag([*FLOOR_MASS, AMD_MASS]),
        "K": chain_matrix([*STOREY_STIFFNESS, AMD_STIFFNESS]),
        "C": chain_matrix([*STOREY_DAMPING, AMD_DAMPING]),
        "B": np.array([[0.0], [0.0], [-1.0], [1.0]]),
        "dof_names": np.array(["floor1", "floor2", "floor3", "amd"]),
        "input_names": np.array(["amd"]),
    }


def main(argv: list[str]) -> Path:
    path = Path(argv[0]) if argv else Path(__file__).with_name("shear_frame.npz")
    np.savez(path, **shear_frame_with_amd())
    return path


if __name__ == "__main__":
    print(main(sys.argv[1:]))

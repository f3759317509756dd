"""Piezoceramic patches: material, geometry and the effective constants of BEAM1.M.

The beam of the beam-piezoelectrics-electronics (BPE) system carries surface-mounted
G-1195 piezoceramic *pairs* (thesis section 3.2.1, Table 3.1, Fig. 3.1-3.2): one patch
on the top face and one on the bottom face over the same span, wired so that both bend
the beam the same way. Following Hagood, Chung and von Flotow (1990) as coded in
BEAM1.M, the three-dimensional constitutive matrices of the material (elastic
stiffness ``Cp`` of hexagonal symmetry, strain constants ``dp``, dielectric matrix
``Dp``) are rotated into beam coordinates (``Rs`` for strain, ``Re`` for the electric
field) and reduced to three scalars used by the Rayleigh-Ritz integrals:

- ``ep``: the effective permittivity across the patch thickness [F/m];
- ``ehat``: the effective piezoelectric stress constant [N/(V m)] (BEAM1.M's
  ``ehat(2,1)``);
- ``cphat``: the effective bending modulus of the ceramic [Pa].

The section properties of a pair (``Ip``, ``Sp``) include both faces, and so do the
mass and capacitance factors ``2 * tp * hp``: a "pair" is two patches. ``Ip`` and
``Sp`` are formed with the patch width ``hp`` (section 3.2.1, the physical section) or,
as BEAM1.M's listing does, with the beam width ``hs`` (reading note 10; the thesis'
data cannot tell them apart, ``hs = hp = 1 in``). A single-face
patch (``faces="top"`` or ``"bottom"``) takes half of each; the shift of the neutral
axis that a single patch would cause is ignored, as the thesis never uses one.

Reading note 2: the thesis text puts pair #1 (actuator) nearest the clamp, but BEAM1.M,
whose positions the published numbers follow, has pair #1 at 1.4-9.4 in and pair #2
(sensor) at 0.1-1.1 in. ``conf/system/patches/thesis.yaml`` follows BEAM1.M.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.core.primitives import ModelError


#: Inch [m]; the thesis geometry is given in inches.
INCH = 0.0254


#: Permittivity of free space as BEAM1.M types it [F/m].
VACUUM_PERMITTIVITY = 8.854e-12


#: Allowed values of :attr:`PatchSpec.faces` and how many patches each means.
FACE_COUNTS = {"pair": 2, "top": 1, "bottom": 1}


@dataclass(frozen=True)
class PiezoMaterial:
    """Piezoceramic material constants (Table 3.1, BEAM1.M; the thesis' G-1195 is
    ``conf/system/material/g1195.yaml``).

    Parameters
    ----------
    density : float
        Mass density ``wp`` [kg/m^3].
    poisson : float
        Poisson's ratio ``vp`` (x-y relation) [-].
    modulus_x : float
        Elastic modulus in x and z, ``Epx`` [Pa].
    modulus_y : float
        Elastic modulus in y (the poling direction), ``Epy`` [Pa].
    d31, d32, d33 : float
        Strain constants [m/V].
    relative_permittivity : float
        Relative permittivity at constant stress along the poling axis [-].
    """

    density: float
    poisson: float
    modulus_x: float
    modulus_y: float
    d31: float
    d32: float
    d33: float
    relative_permittivity: float

    def __post_init__(self) -> None:
        for name in ("density", "modulus_x", "modulus_y", "relative_permittivity"):
            if not getattr(self, name) > 0:
                raise ModelError(f"piezo material {name} must be positive, got {getattr(self, name)!r}")
        if not -1.0 < self.poisson < 1.0:
            # the hexagonal stiffness matrix divides by (vp^2 - 1)
            raise ModelError(f"piezo material poisson must lie in (-1, 1), got {self.poisson!r}")


@dataclass(frozen=True)
class PatchSpec:
    """Geometry of one piezoceramic patch or pair along the beam.

    Parameters
    ----------
    start, end : float
        Ends ``a1 < a2`` of the patch along the beam, measured from the clamp [m].
    thickness : float
        Thickness ``tp`` of one patch [m].
    width : float
        Width ``hp`` of the patch [m], at most the beam's. It enters the mass and
        capacitance, and under ``stiffness_form="rayleigh_ritz"`` the section
        properties ``Ip``, ``Sp``; ``"thesis"`` forms those with the beam width, as
        BEAM1.M's listing does (reading note 10).
    faces : str
        ``"pair"`` (a patch on each face, the thesis' arrangement), ``"top"`` or
        ``"bottom"``.
    """

    start: float
    end: float
    thickness: float
    width: float
    faces: str = "pair"

    def __post_init__(self) -> None:
        if self.faces not in FACE_COUNTS:
            raise ModelError(f"patch faces must be one of {sorted(FACE_COUNTS)}, got {self.faces!r}")
        if not self.thickness > 0:
            raise ModelError(f"patch thickness must be positive, got {self.thickness!r}")
        if not self.width > 0:
            raise ModelError(f"patch width must be positive, got {self.width!r}")
        if not self.start < self.end:
            raise ModelError(f"patch start {self.start!r} must be less than its end {self.end!r}")

    @property
    def length(self) -> float:
        """Length ``a2 - a1`` of the patch [m]."""
        return self.end - self.start

    @property
    def face_count(self) -> int:
        """Number of patches the spec stands for (2 for a pair)."""
        return FACE_COUNTS[self.faces]

    @property
    def occupied_faces(self) -> frozenset[str]:
        """The beam faces (``top``, ``bottom``) this spec covers."""
        return frozenset({"top", "bottom"}) if self.faces == "pair" else frozenset({self.faces})


@dataclass(frozen=True)
class PiezoConstants:
    """Effective constants of the material in beam coordinates (BEAM1.M).

    Parameters
    ----------
    permittivity : float
        ``ep`` [F/m].
    stress_constant : float
        ``ehat(2,1)`` [N/(V m)] (C/m^2).
    bending_modulus : float
        ``Cphat`` [Pa].
    """

    permittivity: float
    stress_constant: float
    bending_modulus: float


def strain_rotation_matrix() -> np.ndarray:
    """Return BEAM1.M's strain rotation ``Rs`` (piezo to beam axes), shape (6, 6)."""
    return np.array(
        [
            [1, 0, 0, 0, 0, 0],
            [0, 0, 1, 0, 0, 0],
            [0, 1, 0, 0, 0, 0],
            [0, 0, 0, 0, 0, 1],
            [0, 0, 0, 0, -1, 0],
            [0, 0, 0, -1, 0, 0],
        ],
        dtype=float,
    )


def field_rotation_matrix() -> np.ndarray:
    """Return BEAM1.M's electric-field rotation ``Re``, shape (3, 3)."""
    return np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]], dtype=float)


def elastic_matrix(*, material: PiezoMaterial) -> np.ndarray:
    """Elastic stiffness of the hexagonal ceramic as BEAM1.M writes it (``T = Cp S``).

    Parameters
    ----------
    material : PiezoMaterial

    Returns
    -------
    cp : ndarray, shape (6, 6)
        Stiffness [Pa]; BEAM1.M keeps only the normal-stress block.
    """
    vp, ex, ey = material.poisson, material.modulus_x, material.modulus_y
    cp = np.zeros((6, 6))
    cp[:2, :2] = np.array([[-ex, -vp * ex], [-vp * ex, -ex]])
    cp[2, 2] = (-1.0 + vp**2) * ey
    return cp / (-1.0 + vp**2)


def strain_constant_matrix(*, material: PiezoMaterial) -> np.ndarray:
    """Strain constants ``dp`` (poling along the material's third axis).

    Returns
    -------
    dp : ndarray, shape (3, 6)
        [m/V].
    """
    dp = np.zeros((3, 6))
    dp[2, :3] = [material.d31, material.d32, material.d33]
    return dp


def dielectric_matrix(*, material: PiezoMaterial) -> np.ndarray:
    """Dielectric matrix at constant strain, ``Dp = diag(0, 0, eps_T) - dp Cp dp^T``.

    Returns
    -------
    dp_matrix : ndarray, shape (3, 3)
        [F/m].
    """
    dp = strain_constant_matrix(material=material)
    eps = np.diag([0.0, 0.0, material.relative_permittivity * VACUUM_PERMITTIVITY])
    return eps - dp @ elastic_matrix(material=material) @ dp.T


def compute_effective_constants(*, material: PiezoMaterial) -> PiezoConstants:
    """Reduce the material matrices to BEAM1.M's ``ep``, ``ehat(2,1)`` and ``Cphat``.

    Parameters
    ----------
    material : PiezoMaterial

    Returns
    -------
    PiezoConstants

    Raises
    ------
    ModelError
        If the effective permittivity is not positive (the coupling exceeds the
        dielectric constant, so the patch would store negative electrical energy).
    """
    rs = strain_rotation_matrix()
    re = field_rotation_matrix()
    cp = elastic_matrix(material=material)
    dp = strain_constant_matrix(material=material)
    field_axis = np.array([0.0, -1.0, 0.0])
    # a bending strain along the beam with the Poisson contraction across it
    strain_shape = np.array([-1.0, material.poisson, 0.0, 0.0, 0.0, 0.0])
    permittivity = float(field_axis @ re.T @ dielectric_matrix(material=material) @ re @ field_axis)
    # BEAM1.M builds the 3-vector [0 1 0]' * (...) and uses its second element
    stress_constant = float(strain_shape @ rs.T @ cp @ dp.T @ re @ field_axis)
    bending_modulus = float(strain_shape @ rs.T @ cp @ rs @ strain_shape)
    if not permittivity > 0:
        raise ModelError(f"piezo effective permittivity must be positive, got {permittivity!r} F/m")
    return PiezoConstants(
        permittivity=permittivity,
        stress_constant=stress_constant,
        bending_modulus=bending_modulus,
    )


def compute_section_properties(*, patch: PatchSpec, width: float, beam_thickness: float) -> tuple[float, float]:
    """Second and first area moments of a patch (pair) about the beam mid-plane.

    Reading note 10: section 3.2.1's ``Ip`` and ``Sp`` are the piezo section's own
    moments, formed with the patch width ``hp``; BEAM1.M's listing forms them with the
    beam width ``hs``. The caller chooses (:func:`pipeline.systems.bpe.beam.section_width`):
    ``hs`` under ``stiffness_form="thesis"``, ``hp`` under ``"rayleigh_ritz"``. The two
    agree on the thesis' data (``hs = hp = 1 in``).

    Parameters
    ----------
    patch : PatchSpec
    width : float
        Width ``h`` the moments are formed with [m]: ``hp`` (the physical section) or
        ``hs`` (BEAM1.M's listing).
    beam_thickness : float
        Beam thickness ``ts`` [m].

    Returns
    -------
    second_moment : float
        ``Ip = (2/3) h ((ts/2 + tp)^3 - (ts/2)^3)`` for a pair [m^4].
    first_moment : float
        ``Sp = h ((ts/2 + tp)^2 - (ts/2)^2)`` for a pair [m^3].
    """
    if not width > 0:
        raise ModelError(f"section width must be positive, got {width!r}")
    half = beam_thickness / 2.0
    outer = half + patch.thickness
    faces = patch.face_count
    second_moment = faces / 3.0 * width * (outer**3 - half**3)
    first_moment = faces / 2.0 * width * (outer**2 - half**2)
    return second_moment, first_moment

"""Cantilevered beam with piezoceramic pairs: mode shapes and Rayleigh-Ritz matrices.

Thesis section 3.2.1, Appendix B and BEAM1.M. The beam is clamped at ``x = 0`` and
free at ``x = l`` (Appendix B labels the two ends the wrong way round, reading note 7).
The assumed displacement shapes are the cantilever's own mode shapes

    psi_n(x) = cosh(b x) - cos(b x) - sigma_n (sinh(b x) - sin(b x)),  b = beta_n / l,

with ``beta_n`` the roots of ``1 + cos(beta) cosh(beta) = 0``, normalised so that
``int_0^l psi_n^2 dx = l`` and ``|psi_n(l)| = 2`` ("the mode shape is 2 at the tip").
They are evaluated in an exponentially scaled form (:func:`mode_shapes`) that stays
accurate for high modes.

Rayleigh-Ritz with modal coordinates ``r`` gives ``M r'' + D r' + K r = Theta v`` and
``q = Theta^T r + C_p v``:

- mass ``M = ws hs ts int_0^l psi psi^T + sum_p wp (2 tp hp) int_p psi psi^T`` [kg];
- stiffness, in one of two forms (``stiffness_form``, reading note 1):

  * ``"thesis"``: BEAM1.M as published, ``K_ij = mu_i^2 mu_j^2 (Is Cshat int_0^l
    psi_i psi_j + sum_p Ip Cphat int_p psi_i psi_j)`` with ``mu = beta / l``. Over
    the whole beam this equals the curvature integral; over a patch it does not.
    Each pair's ``Ip`` and ``Sp`` are formed with the *beam* width ``hs``, as the
    listing does (reading note 10); a patch narrower than the beam is then stiffer
    and more strongly coupled than its section, and the structure's ``notes`` say so.
    The published frequencies and poles come from this form.
  * ``"rayleigh_ritz"``: section 3.2.1's ``K = Is Cshat int_0^l psi'' psi''^T +
    sum_p Ip Cphat int_p psi'' psi''^T``, with each pair's ``Ip`` and ``Sp`` formed
    with its own width ``hp`` (the piezo section's moments). On the thesis' data
    (``hp = hs``) it raises the first three frequencies (first: 19.44 Hz against
    14.67 Hz) and lowers the fourth slightly.

- the beam's bending modulus ``Cshat``: BEAM1.M's ``[-1 vs 0 0 0 0] Cs [-1 vs 0 0 0
  0]^T = Es (1 - vs - vs^2 - vs^3) / ((1 + vs)(1 - 2 vs))`` by default, 1.168 ``Es`` at
  ``vs = 0.334`` (a bare beam's frequencies 8.06 % above Euler-Bernoulli's); ``Es`` or
  ``Es / (1 - vs^2)`` by choice (:class:`BendingModulus`, ``system.beam.bending_modulus``);
- coupling ``Theta[:, p] = Sp ehat int_p psi'' dx / tp`` [N/V] (``Sp`` with the width
  the stiffness form names);
- capacitance ``C_p = diag(ep (2 tp hp) (a2 - a1) / tp^2)`` [F];
- modal damping ``D = M diag(2 zeta wn)``, ``wn = sort(sqrt(eig(M^-1 K)))`` [N s/m].

Integrals use Gauss-Legendre quadrature on each segment (the beam, each patch). With
the default point count (``max(64, 4 n_modes)``) every matrix entry changes by less
than 1e-12 of that matrix's largest entry when the count is doubled (measured
<= 2e-13 for 4 to 20 modes).
"""

from __future__ import annotations

import enum
import functools
import logging
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from pipeline.core.primitives import ModelError
from pipeline.core.roots import brentq
from pipeline.systems.bpe.piezo import PatchSpec, PiezoMaterial, compute_effective_constants, compute_section_properties


logger = logging.getLogger(__name__)


#: Stiffness forms understood by :func:`assemble_piezostructure`.
STIFFNESS_FORMS = ("thesis", "rayleigh_ritz")


class BendingModulus(str, enum.Enum):
    """The modulus ``Cshat`` the beam bends with [Pa] (``system.beam.bending_modulus``;
    docs/thesis.md "Reading the thesis").

    BEAM1.M contracts the isotropic 3-D stiffness ``Cs`` with the strain shape ``[-1, vs,
    0, 0, 0, 0]``: the width contracts by Poisson's ratio as under a uniaxial stress, but
    the thickness not at all, and holding it adds stiffness. That gives ``Es (1 - vs - vs^2
    - vs^3) / ((1 + vs)(1 - 2 vs))``, 1.168 ``Es`` at the aluminium's ``vs = 0.334``: the
    bare beam's ``EI`` is 16.8 % above Euler-Bernoulli's and its natural frequencies 8.06 %
    (their ratio is the square root). Neither the thesis' text nor the listing says why.
    ``plane_strain`` (no width strain) is 1.126 ``Es`` there.
    """

    #: BEAM1.M's contraction (the thesis' numbers).
    THESIS = "thesis"
    #: ``Es``: a slender beam free to contract sideways (the Euler-Bernoulli beam).
    EULER_BERNOULLI = "euler_bernoulli"
    #: ``Es / (1 - vs^2)``: no lateral strain (a wide plate in cylindrical bending).
    PLANE_STRAIN = "plane_strain"


@dataclass(frozen=True)
class BeamSpec:
    """The host beam (Table 3.1, BEAM1.M; the thesis' beam is ``conf/system/beam/aluminium.yaml``).

    Parameters
    ----------
    length : float
        Length ``l`` from the clamp to the free tip [m].
    width : float
        Width ``hs`` [m].
    thickness : float
        Thickness ``ts`` [m].
    density : float
        Mass density ``ws`` [kg/m^3].
    modulus : float
        Elastic modulus ``Es`` [Pa].
    poisson : float
        Poisson's ratio ``vs`` [-].
    bending_modulus : BendingModulus or str
        Which modulus the beam bends with (:class:`BendingModulus`; its value as text
        is taken too).
    """

    length: float
    width: float
    thickness: float
    density: float
    modulus: float
    poisson: float
    bending_modulus: BendingModulus = BendingModulus.THESIS

    def __post_init__(self) -> None:
        choice = self.bending_modulus
        try:
            object.__setattr__(self, "bending_modulus", BendingModulus(choice))
        except ValueError:
            raise ModelError(f"beam bending_modulus must be one of {', '.join(m.value for m in BendingModulus)}, "
                             f"got {choice!r}") from None
        for name in ("length", "width", "thickness", "density", "modulus"):
            if not getattr(self, name) > 0:
                raise ModelError(f"beam {name} must be positive, got {getattr(self, name)!r}")
        if not -1.0 < self.poisson < 0.5:
            # the isotropic stiffness matrix divides by (1 + vs)(1 - 2 vs)
            raise ModelError(f"beam poisson must lie in (-1, 0.5), got {self.poisson!r}")

    @property
    def second_moment(self) -> float:
        """Area moment of inertia ``Is = hs ts^3 / 12`` [m^4]."""
        return self.width * self.thickness**3 / 12.0


@dataclass(frozen=True)
class Piezostructure:
    """Rayleigh-Ritz matrices of the beam with its patches.

    Parameters
    ----------
    mass : ndarray, shape (n, n)
        ``M`` [kg].
    stiffness : ndarray, shape (n, n)
        ``K`` [N/m].
    damping : ndarray, shape (n, n)
        ``D = M diag(2 zeta wn)`` [N s/m]. Not symmetric: only its symmetric part
        dissipates (``P = r'^T D r' = r'^T sym(D) r'``).
    coupling : ndarray, shape (n, p)
        ``Theta``, one column per patch [N/V].
    capacitance : ndarray, shape (p, p)
        Diagonal ``C_p`` [F].
    wavenumbers : ndarray, shape (n,)
        ``beta_n = mu_n l`` [-].
    natural_frequencies : ndarray, shape (n,)
        Sorted ``sqrt(eig(M^-1 K))`` [rad/s].
    length : float
        Beam length [m].
    stiffness_form : str
    zeta : float
        Modal damping ratio [-].
    quadrature_points : int
        Gauss-Legendre points per segment.
    notes : tuple of str
        Readings of the model a run should report, one line each (a ``"thesis"``
        structure whose patches are narrower than the beam); empty when there are none.
    """

    mass: np.ndarray
    stiffness: np.ndarray
    damping: np.ndarray
    coupling: np.ndarray
    capacitance: np.ndarray
    wavenumbers: np.ndarray
    natural_frequencies: np.ndarray
    length: float
    stiffness_form: str
    zeta: float
    quadrature_points: int
    notes: tuple[str, ...] = ()

    @property
    def n_modes(self) -> int:
        return self.mass.shape[0]

    @property
    def n_patches(self) -> int:
        return self.coupling.shape[1]


def beam_elastic_matrix(*, beam: BeamSpec) -> np.ndarray:
    """Isotropic elastic stiffness ``Cs`` of the beam (``T = Cs S``).

    Returns
    -------
    cs : ndarray, shape (6, 6)
        [Pa].
    """
    vs = beam.poisson
    cs = np.zeros((6, 6))
    cs[:3, :3] = vs
    cs[np.arange(3), np.arange(3)] = 1.0 - vs
    cs[np.arange(3, 6), np.arange(3, 6)] = 0.5 - vs
    return beam.modulus / ((1.0 + vs) * (1.0 - 2.0 * vs)) * cs


def compute_beam_bending_modulus(*, beam: BeamSpec) -> float:
    """Effective bending modulus ``Cshat`` of the beam [Pa], as ``beam.bending_modulus``
    names it (:class:`BendingModulus`).

    ``thesis`` (BEAM1.M): ``[-1 vs 0 0 0 0] Cs [-1 vs 0 0 0 0]^T``, the 3-D stiffness
    contracted with the strain shape ``[-1, vs, 0]``, which is ``Es (1 - vs - vs^2 - vs^3)
    / ((1 + vs)(1 - 2 vs))``; ``euler_bernoulli``: ``Es``; ``plane_strain``: ``Es / (1 -
    vs^2)``.
    """
    choice = beam.bending_modulus
    if choice is BendingModulus.EULER_BERNOULLI:
        return float(beam.modulus)
    if choice is BendingModulus.PLANE_STRAIN:
        return float(beam.modulus / (1.0 - beam.poisson**2))
    shape = np.array([-1.0, beam.poisson, 0.0, 0.0, 0.0, 0.0])
    return float(shape @ beam_elastic_matrix(beam=beam) @ shape)


def _sech(x: np.ndarray) -> np.ndarray:
    # written with e^-x so that large arguments underflow to 0 instead of overflowing
    e = np.exp(-np.abs(x))
    return 2.0 * e / (1.0 + e * e)


def cantilever_wavenumbers(*, n_modes: int) -> np.ndarray:
    """Roots ``beta_n`` of ``1 + cos(beta) cosh(beta) = 0`` (clamped-free beam).

    Each root is found by Brent's method on the bounded form ``cos(x) + sech(x) = 0``
    in ``[(n - 1) pi, n pi]``, the interval holding the root near ``(2n - 1) pi / 2``.

    Parameters
    ----------
    n_modes : int
        Number of roots, at least 1.

    Returns
    -------
    beta : ndarray, shape (n_modes,)
        Dimensionless wavenumbers ``mu_n l`` [-] (1.8751, 4.6941, 7.8548, ...).
    """
    if int(n_modes) != n_modes or n_modes < 1:
        raise ModelError(f"n_modes must be an integer of at least 1, got {n_modes!r}")

    def residual(x: float) -> float:
        return float(np.cos(x) + _sech(np.asarray(x)))

    return np.array(
        [
            brentq(residual, (n - 1) * np.pi, n * np.pi, xtol=1e-15, rtol=4.0 * np.finfo(float).eps)
            for n in range(1, int(n_modes) + 1)
        ]
    )


def mode_shapes(*, x: np.ndarray, wavenumbers: np.ndarray, length: float) -> tuple[np.ndarray, np.ndarray]:
    """Cantilever mode shapes and their second derivatives, accurate for high modes.

    The textbook form subtracts ``cosh`` and ``sigma sinh``, both of size ``e^beta``,
    and loses all digits near the tip by mode ~10. Here ``cosh(bx) - sigma sinh(bx)``
    is rewritten as ``g e^{-b(l - x)} + (1 + sigma)/2 e^{-bx}`` with

        D = 1 - e^{-2 beta} + 2 e^{-beta} sin(beta),
        g = (sin(beta) - cos(beta) - e^{-beta}) / D,
        sigma = (1 + e^{-2 beta} + 2 e^{-beta} cos(beta)) / D,

    so every term is O(1).

    Parameters
    ----------
    x : array_like, shape (k,)
        Positions from the clamp [m].
    wavenumbers : array_like, shape (n,)
        ``beta_n`` from :func:`cantilever_wavenumbers` [-].
    length : float
        Beam length ``l`` [m].

    Returns
    -------
    psi : ndarray, shape (k, n)
        Mode shapes [-], ``psi_n(0) = 0``, ``psi_n(l) = 2 (-1)^(n+1)``.
    psi_dd : ndarray, shape (k, n)
        Second derivatives ``d^2 psi / dx^2`` [1/m^2].
    """
    if not length > 0:
        raise ModelError(f"beam length must be positive, got {length!r}")
    x = np.asarray(x, dtype=float).ravel()
    beta = np.asarray(wavenumbers, dtype=float).ravel()
    mu = beta / length
    e = np.exp(-beta)
    denom = 1.0 - e * e + 2.0 * e * np.sin(beta)
    g = (np.sin(beta) - np.cos(beta) - e) / denom
    sigma = (1.0 + e * e + 2.0 * e * np.cos(beta)) / denom
    arg = np.outer(x, mu)
    grow = g * np.exp(-(beta - arg))
    decay = 0.5 * (1.0 + sigma) * np.exp(-arg)
    trig = np.cos(arg) - sigma * np.sin(arg)
    psi = grow + decay - trig
    psi_dd = mu**2 * (grow + decay + trig)
    return psi, psi_dd


def gauss_legendre_nodes(*, start: float, end: float, points: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre nodes and weights on ``[start, end]``.

    Returns
    -------
    x : ndarray, shape (points,)
        Nodes [m].
    w : ndarray, shape (points,)
        Weights [m].
    """
    t, w = _legendre_nodes(int(points))
    half = 0.5 * (end - start)
    return half * t + 0.5 * (end + start), half * w


@functools.lru_cache(maxsize=16)
def _legendre_nodes(points: int) -> tuple[np.ndarray, np.ndarray]:
    # Kept per point count: numpy's leggauss takes 3 ms at 64 points, three segments a
    # model, and a batch builds a model per point (read-only, so no caller changes them).
    t, w = np.polynomial.legendre.leggauss(points)
    t.setflags(write=False)
    w.setflags(write=False)
    return t, w


def resolve_quadrature_points(*, quadrature_points: int | None, n_modes: int) -> int:
    """Return the point count to use: the given one, or ``max(64, 4 n_modes)``.

    Parameters
    ----------
    quadrature_points : int or None
        Gauss-Legendre points per segment, at least 2; ``None`` for the default.
    n_modes : int

    Returns
    -------
    points : int
    """
    if quadrature_points is None:
        return max(64, 4 * int(n_modes))
    if int(quadrature_points) != quadrature_points or quadrature_points < 2:
        raise ModelError(f"quadrature_points must be an integer of at least 2, got {quadrature_points!r}")
    return int(quadrature_points)


def validate_layout(*, beam: BeamSpec, patches: Sequence[PatchSpec]) -> None:
    """Raise :class:`ModelError` if a patch leaves the beam or two patches overlap.

    A patch leaves the beam when its span runs past either end or it is wider than the
    beam (a surface-mounted patch cannot overhang the face it is bonded to). Two
    patches overlap when they share a face and their spans share more than a point; a
    pair occupies both faces.

    Parameters
    ----------
    beam : BeamSpec
    patches : sequence of PatchSpec
    """
    for index, patch in enumerate(patches, start=1):
        if patch.start < 0 or patch.end > beam.length:
            raise ModelError(
                f"patch {index} spans [{patch.start:g}, {patch.end:g}] m, outside the beam [0, {beam.length:g}] m"
            )
        if patch.width > beam.width:
            raise ModelError(f"patch {index} is {patch.width:g} m wide, wider than the beam ({beam.width:g} m)")
    for i, first in enumerate(patches):
        for j in range(i + 1, len(patches)):
            second = patches[j]
            shared = first.occupied_faces & second.occupied_faces
            if shared and first.start < second.end and second.start < first.end:
                raise ModelError(f"patches {i + 1} and {j + 1} overlap on the {'/'.join(sorted(shared))} face")


def section_width(*, beam: BeamSpec, patch: PatchSpec, stiffness_form: str) -> float:
    """Width a patch's ``Ip`` and ``Sp`` are formed with under ``stiffness_form`` [m].

    ``"thesis"``: the beam width ``hs``, as BEAM1.M's listing has it; ``"rayleigh_ritz"``:
    the patch width ``hp``, the piezo section's own (reading note 10).

    Parameters
    ----------
    beam : BeamSpec
    patch : PatchSpec
    stiffness_form : str
        ``"thesis"`` or ``"rayleigh_ritz"``.

    Returns
    -------
    width : float
        [m].
    """
    if stiffness_form not in STIFFNESS_FORMS:
        raise ModelError(f"stiffness_form must be one of {STIFFNESS_FORMS}, got {stiffness_form!r}")
    return float(beam.width) if stiffness_form == "thesis" else float(patch.width)


def compute_modal_damping(*, mass: np.ndarray, stiffness: np.ndarray, zeta: float) -> tuple[np.ndarray, np.ndarray]:
    """BEAM1.M's modal damping ``D = M diag(2 zeta wn)``.

    Parameters
    ----------
    mass, stiffness : ndarray, shape (n, n)
        [kg], [N/m].
    zeta : float
        Modal damping ratio [-], non-negative.

    Returns
    -------
    damping : ndarray, shape (n, n)
        [N s/m]; not symmetric, only ``sym(D)`` dissipates.
    wn : ndarray, shape (n,)
        Sorted ``sqrt(eig(M^-1 K))`` [rad/s].
    """
    if not zeta >= 0:
        raise ModelError(f"damping ratio zeta must be non-negative, got {zeta!r}")
    # M^-1 K is similar to a symmetric positive definite matrix: its spectrum is real
    eigs = np.linalg.eigvals(np.linalg.solve(mass, stiffness)).real
    if np.any(eigs <= 0):
        raise ModelError("stiffness matrix is not positive definite")
    wn = np.sort(np.sqrt(eigs))
    return mass @ np.diag(2.0 * zeta * wn), wn


def assemble_piezostructure(
    *,
    beam: BeamSpec,
    patches: Sequence[PatchSpec],
    material: PiezoMaterial,
    n_modes: int,
    stiffness_form: str,
    zeta: float,
    quadrature_points: int | None = None,
) -> Piezostructure:
    """Mass, stiffness, damping, coupling and capacitance matrices (BEAM1.M).

    Parameters
    ----------
    beam : BeamSpec
    patches : sequence of PatchSpec
        Patches (pairs) in the order of the columns of ``Theta``.
    material : PiezoMaterial
        Shared by every patch, as in BEAM1.M.
    n_modes : int
        Number of cantilever mode shapes retained (the thesis' value is in
        ``conf/system/bpe.yaml``).
    stiffness_form : str
        ``"thesis"`` or ``"rayleigh_ritz"`` (module docstring, reading notes 1 and 10):
        the stiffness integral and the width of each pair's ``Ip``, ``Sp``.
    zeta : float
        Modal damping ratio [-].
    quadrature_points : int or None
        Gauss-Legendre points per segment; ``None`` for ``max(64, 4 n_modes)``.

    Returns
    -------
    Piezostructure
        Its ``notes`` name each patch narrower than the beam under ``"thesis"``.

    Raises
    ------
    ModelError
        One line: a patch off the beam, wider than it or overlapping another, or a bad
        setting.
    """
    if stiffness_form not in STIFFNESS_FORMS:
        raise ModelError(f"stiffness_form must be one of {STIFFNESS_FORMS}, got {stiffness_form!r}")
    patches = tuple(patches)
    validate_layout(beam=beam, patches=patches)
    beta = cantilever_wavenumbers(n_modes=n_modes)
    points = resolve_quadrature_points(quadrature_points=quadrature_points, n_modes=n_modes)
    mu = beta / beam.length
    mu2 = np.outer(mu**2, mu**2)
    constants = compute_effective_constants(material=material)
    cshat = compute_beam_bending_modulus(beam=beam)

    def segment_integrals(start: float, end: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        x, w = gauss_legendre_nodes(start=start, end=end, points=points)
        psi, psi_dd = mode_shapes(x=x, wavenumbers=beta, length=beam.length)
        gram = (psi.T * w) @ psi
        curvature = (psi_dd.T * w) @ psi_dd if stiffness_form == "rayleigh_ritz" else mu2 * gram
        return gram, curvature, psi_dd.T @ w

    gram, curvature, _ = segment_integrals(0.0, beam.length)
    mass = beam.density * beam.width * beam.thickness * gram
    stiffness = beam.second_moment * cshat * curvature
    coupling = np.zeros((beta.size, len(patches)))
    capacitance = np.zeros((len(patches), len(patches)))
    notes = []
    for p, patch in enumerate(patches):
        gram, curvature, curvature_sum = segment_integrals(patch.start, patch.end)
        width = section_width(beam=beam, patch=patch, stiffness_form=stiffness_form)
        if width != patch.width:
            # only the listing's reading differs from the physical section; say where it applies
            notes.append(
                f"patch {p + 1} is {patch.width:g} m wide but its Ip, Sp use the beam width {beam.width:g} m "
                f"(stiffness_form=thesis, BEAM1.M's listing; rayleigh_ritz uses the patch width)"
            )
        second_moment, first_moment = compute_section_properties(
            patch=patch, width=width, beam_thickness=beam.thickness
        )
        faces = patch.face_count
        mass = mass + material.density * faces * patch.thickness * patch.width * gram
        stiffness = stiffness + second_moment * constants.bending_modulus * curvature
        coupling[:, p] = first_moment * constants.stress_constant * curvature_sum / patch.thickness
        capacitance[p, p] = (
            constants.permittivity * faces * patch.thickness * patch.width * patch.length / patch.thickness**2
        )
    # the quadrature leaves rounding-level asymmetry; the exact matrices are symmetric
    mass = 0.5 * (mass + mass.T)
    stiffness = 0.5 * (stiffness + stiffness.T)
    damping, wn = compute_modal_damping(mass=mass, stiffness=stiffness, zeta=zeta)
    logger.debug("piezostructure: %d modes, %s stiffness, f1 = %.6g Hz", beta.size, stiffness_form, wn[0] / (2 * np.pi))
    return Piezostructure(
        mass=mass,
        stiffness=stiffness,
        damping=damping,
        coupling=coupling,
        capacitance=capacitance,
        wavenumbers=beta,
        natural_frequencies=wn,
        length=float(beam.length),
        stiffness_form=stiffness_form,
        zeta=float(zeta),
        quadrature_points=points,
        notes=tuple(notes),
    )

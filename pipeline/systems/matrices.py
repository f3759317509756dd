"""A structure of your own, from its matrices: ``M x'' + C x' + K x = B u``.

The model (docs/own-structure.md "Your own structure from matrices"):

- ``system.file``: a ``.npz`` (numpy) or ``.mat`` (MATLAB, read by
  :func:`scipy.io.loadmat`) file holding the arrays ``M`` (mass, n_dof x n_dof), ``K``
  (stiffness, n_dof x n_dof), ``B`` (force influence, n_dof x n_inputs: column ``j``
  spreads input ``j`` [N] over the DOFs) and optionally ``C`` (damping, n_dof x
  n_dof) and ``dof_names``, ``input_names`` (arrays of text); or MatrixMarket ``.mtx``
  files, one per matrix (:func:`scipy.io.mmread`), given as a folder holding ``M.mtx``,
  ``K.mtx``, ``B.mtx`` (and ``C.mtx``) or as a mapping ``{M: m.mtx, K: k.mtx, B: b.mtx}``.
  Sparse arrays are made dense. Units are the model's own, consistent SI units.
- Damping, exactly one of: ``C`` in the file; ``system.zeta``, modal damping ratios
  (one value, or one per retained mode), ``C = M Phi diag(2 zeta_j omega_j) Phi^T M``;
  ``system.rayleigh = [alpha, beta]``, ``C = alpha M + beta K``.
- ``system.n_modes``: keep the lowest modes only (the model then runs in mass-normalised
  modal coordinates ``q``, ``x = Phi_r q``, with ``Phi`` from
  ``scipy.linalg.eigh(K, M)``: ``Phi^T M Phi = I``, ``Phi^T K Phi = diag(omega^2)``).

States ``[x; v]``: ``position_<dof>_m`` then ``velocity_<dof>_m_per_s`` for every DOF
(``<dof>`` is ``system.dof_names[i]`` or ``i``, 1-based), or with reduction
``modal_coordinate_<j>_m_sqrt_kg`` then ``modal_velocity_<j>_m_sqrt_kg_per_s``; inputs
``force_<input>_N`` (``<input>``: ``system.input_names[j]`` or ``j``), the columns of ``B``.

Primitives, all derived from the matrices as quadratic forms over ``s = [x; u]``:
``kinetic_energy`` (storage, 1/2 v^T M v), ``strain_energy`` (storage, 1/2 x^T K x),
``damping`` (dissipator, v^T C v, the DOFs' damping forces ``C v`` times their
velocities) and one source per input, ``force_<input>`` (u_j times the work-conjugate
velocity ``B[:, j]^T v``). With modal damping the balance runs per mode instead:
``kinetic_mode_<j>``, ``strain_mode_<j>`` (storage) and ``damping_mode_<j>``
(dissipator, 2 zeta_j omega_j qdot_j^2), and the whole-model ``kinetic_energy``,
``strain_energy`` and ``damping`` are their sums (aggregates, outside the balance).

Piezoelectric patches (optional): the file's ``Theta`` (n_dof x n_patches, [N/V]) and
``Cp`` (n_patches, [F]): ``M x'' + C x' + K x = B u + Theta V`` and the electrodes' charge
``Theta^T x + Cp V`` (``K`` is then the short-circuit stiffness). Each patch, by
``system.patches.<name>.connection``: ``shorted`` (the default, ``V = 0``), ``open`` (no
current, electrodes uncharged: ``V = -Theta^T x / Cp``, a stiffening, no state), ``shunt`` (a resistor ``r``
[ohm], or ``r`` and an inductor ``l`` [H] in series, whose current
``shunt_current_<name>_A`` is a state) or ``driven`` (the voltage is an input,
``voltage_<name>_V``). Primitives ``patch_<name>_capacitance`` (storage, 1/2 Cp V^2),
``patch_<name>_coupling`` (coupling, -V Theta^T v: from the structure into the
electrodes), ``patch_<name>_shunt_resistor``, ``patch_<name>_shunt_inductor`` and, driven,
``patch_<name>_source`` (V Theta^T v; the ideal source charges Cp with its voltage, so Cp's
energy is the source's and is not listed).

Initial conditions (:class:`MatricesInitialConfig`, ``conf/ic/matrices.yaml``): ``x0``,
the whole physical state (2 n_dof values, ``[x; v]``, then optionally the patches'
electrical states), or ``mode`` with ``amplitude`` (the undamped mode shape scaled so
that its largest displacement is ``amplitude``, released at rest). With reduction ``x0``
is projected on the retained modes and the energy of the dropped modes is reported (runs
``dropped_initial_energy_J``, a ``status_detail`` note).

Bad input is one line (:class:`~pipeline.core.primitives.ModelError` or
:class:`~pipeline.dynamics.simulate.SimulationError`): a missing, unreadable or
unsupported file, missing arrays (naming those found), wrong shapes, NaN or infinity,
non-symmetric ``M`` or ``K`` (beyond :data:`SYMMETRY_TOLERANCE` of the largest entry),
``M`` not positive definite, ``K`` or the symmetric part of ``C`` indefinite (an
eigenvalue below :data:`DEFINITENESS_TOLERANCE` times the largest), not exactly one
damping form. A ``C`` that is not symmetric is taken as it is: its skew part is
gyroscopic (it does no work), and ``damping`` dissipates ``v^T C v`` through its
symmetric part.
"""

from __future__ import annotations

import enum
import hashlib
import math
import os
import re
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Optional

import numpy as np
import scipy.linalg
from omegaconf import MISSING

from pipeline.core.primitives import Kind, ModelError, PlantModel, Primitive, symmetrize
from pipeline.dynamics.simulate import SimulationError
from pipeline.energy.disturbance import DisturbanceConfig, DisturbanceInputs
from pipeline.systems.base import (FieldType, PostProcessed, PrimitiveDisplay, RunField, SystemParts, float_list,
                                   recorded_ic_name)

#: Largest accepted ``max |A - A^T|`` of ``M`` and ``K``, relative to ``max |A|`` [-]
#: (text exports of finite-element codes round at 1e-16 to 1e-12).
SYMMETRY_TOLERANCE = 1e-9

#: ``M`` is refused unless its smallest eigenvalue exceeds this times its largest, ``K``
#: and ``C`` if their smallest is below minus this times their largest [-].
DEFINITENESS_TOLERANCE = 1e-12

#: The arrays a model file must hold, and the optional ones.
REQUIRED_ARRAYS = ("M", "K", "B")
OPTIONAL_ARRAYS = ("C", "Theta", "Cp", "dof_names", "input_names", "patch_names")

#: File forms by suffix.
SUFFIXES = (".npz", ".mat", ".mtx")

#: Dense float64 matrices of the DOFs' size building the model takes (M, K, C, their
#: copies, the eigenproblem's workspace and modes), for the size guard.
DOF_MATRICES = 12

_NAME = re.compile(r"^[A-Za-z0-9_]+$")


@dataclass
class MatricesSystemConfig:
    """A structure from its matrices (module :mod:`pipeline.systems.matrices`). Give
    ``file``; damping from the file's ``C``, ``zeta`` or ``rayleigh`` (exactly one)."""

    name: str = "matrices"
    file: Any = MISSING  # .npz or .mat path, an .mtx folder, or {M: m.mtx, K: k.mtx, B: b.mtx[, C: c.mtx]}
    zeta: Any = None  # modal damping ratio [-]: one value, or one per (retained) mode
    rayleigh: Optional[list[float]] = None  # [alpha 1/s, beta s]: C = alpha M + beta K
    n_modes: Optional[int] = None  # keep the lowest n_modes modes (null: all DOFs)
    dof_names: Optional[list[str]] = None  # one per DOF (default: the file's, else 1..n_dof)
    input_names: Optional[list[str]] = None  # one per column of B (default: the file's, else 1..n_inputs)
    patch_names: Optional[list[str]] = None  # one per column of Theta (default: the file's, else 1..n_patches)
    patches: Any = None  # {name: {connection: shorted|open|shunt|driven, r: ohm, l: H}}; unlisted: shorted


@dataclass
class MatricesInitialConfig:
    """Initial state of a matrix model: give exactly one of ``mode`` and ``x0``."""

    name: str = MISSING
    mode: Optional[int] = None  # undamped mode number, 1 = lowest frequency
    amplitude: Optional[float] = None  # largest displacement of the mode shape [m]
    x0: Optional[list[float]] = None  # [x_1 .. x_n m, v_1 .. v_n m/s], the whole physical state


IC_CHOICES = ("mode", "x0")
IC_OPTION_CHOICES = {"matrices": "mode"}


class DampingForm(str, enum.Enum):
    """Where the damping comes from (the runs column ``damping_form``)."""

    MATRIX = "matrix"
    MODAL = "modal"
    RAYLEIGH = "rayleigh"


# --------------------------------------------------------------------- reading
def _source(file: Any) -> tuple[str, dict[str, Path]]:
    """The file form and the path of each file: ``("npz"|"mat", {"": path})`` or
    ``("mtx", {"M": path, ...})``; ModelError for a bad ``system.file``."""
    if isinstance(file, Mapping):
        paths = {}
        for key, value in file.items():
            if key not in ("M", "K", "B", "C", "Theta", "Cp"):
                raise ModelError(f"system.file: unknown matrix {key!r} (give M, K, B and optionally C, "
                                 f"each an .mtx file)")
            if not isinstance(value, (str, os.PathLike)):
                raise ModelError(f"system.file.{key} must be a path to an .mtx file, got {value!r}")
            paths[key] = Path(value)
        return "mtx", paths
    if file is None or str(file) in ("", "???") or not isinstance(file, (str, os.PathLike)):
        raise ModelError("system.file must name the model: an .npz or .mat file, a folder of .mtx files, "
                         f"or {{M: m.mtx, K: k.mtx, B: b.mtx}}; got {file!r}")
    path = Path(file)
    if path.is_dir():
        found = {p.stem: p for p in sorted(path.glob("*.mtx"))}
        if not found:
            raise ModelError(f"system.file: folder {path} holds no .mtx files (expected M.mtx, K.mtx, B.mtx)")
        return "mtx", {key: found[key] for key in ("M", "K", "B", "C", "Theta", "Cp") if key in found} or found
    if not path.exists():
        raise ModelError(f"system.file: no file {path}")
    suffix = path.suffix.lower()
    if suffix not in (".npz", ".mat"):
        raise ModelError(f"system.file: {path} is not a model file (give .npz, .mat, a folder of .mtx files "
                         "or a mapping {M: m.mtx, K: k.mtx, B: b.mtx})")
    return suffix[1:], {"": path}


def _names(value: Any) -> list[str]:
    """Text entries of an array read from a file: numpy text, or a MATLAB char array
    (rows, which ``loadmat`` gives as strings) or cell array (objects holding strings)."""
    arr = np.asarray(value)
    if arr.dtype.kind in "US":
        return [str(s).strip() for s in arr.ravel()]
    return [str(np.asarray(item).ravel()[0]).strip() if np.asarray(item).size else "" for item in arr.ravel()]


def read_model_file(file: Any) -> tuple[dict[str, Any], str]:
    """The arrays of a model file, as read (dense or sparse), and a description of it.

    Parameters
    ----------
    file : str, PathLike or mapping
        ``system.file`` (the module docstring).

    Returns
    -------
    arrays : dict
        Every array the file holds by name (``M``, ``K``, ``B``, ``C``, ``dof_names``, ...).
    where : str
        The file (or files) read, for messages and the runs table.

    Raises
    ------
    ModelError
        A missing or unreadable file, or one without ``M``, ``K`` or ``B`` (naming what
        it holds).
    """
    form, paths = _source(file)
    arrays: dict[str, Any] = {}
    if form == "mtx":
        import scipy.io

        for key, path in paths.items():
            if not path.exists():
                raise ModelError(f"system.file.{key}: no file {path}")
            try:
                arrays[key] = scipy.io.mmread(str(path))
            except Exception as exc:  # noqa: BLE001 - any reader failure is an unreadable file
                raise ModelError(f"system.file.{key}: cannot read {path} as MatrixMarket "
                                 f"({type(exc).__name__}: {exc})".replace("\n", " ")) from None
        where = ", ".join(f"{key}={path}" for key, path in paths.items())
    else:
        path = paths[""]
        where = str(path)
        try:
            if form == "npz":
                with np.load(path, allow_pickle=False) as data:
                    arrays = {key: data[key] for key in data.files}
            else:
                import scipy.io

                arrays = {key: value for key, value in scipy.io.loadmat(str(path)).items()
                          if not key.startswith("__")}
        except Exception as exc:  # noqa: BLE001 - any reader failure is an unreadable file
            raise ModelError(f"system.file: cannot read {path} as .{form} ({type(exc).__name__}: {exc})"
                             .replace("\n", " ")) from None
    missing = [key for key in REQUIRED_ARRAYS if key not in arrays]
    if missing:
        found = ", ".join(sorted(arrays)) or "nothing"
        raise ModelError(f"system.file {where}: no array {' or '.join(missing)} (found: {found}); "
                         f"give M, K, B and optionally C")
    return arrays, where


def write_model_file(path: str | os.PathLike, arrays: Mapping[str, Any]) -> Path:
    """Write a model's arrays as ``system.file`` reads them: ``.npz`` (numpy) or ``.mat``
    (MATLAB 5, :func:`scipy.io.savemat`; names as cells).

    Parameters
    ----------
    path : str or PathLike
        Ending in ``.npz`` or ``.mat``.
    arrays : mapping
        ``M``, ``K``, ``B`` and any of ``C``, ``Theta``, ``Cp`` (arrays), ``dof_names``,
        ``input_names``, ``patch_names`` (lists of text).

    Returns
    -------
    Path

    Raises
    ------
    ModelError
        Another suffix, or ``M``, ``K`` or ``B`` missing.
    """
    path = Path(path)
    missing = [key for key in REQUIRED_ARRAYS if key not in arrays]
    if missing:
        raise ModelError(f"write_model_file: no {' or '.join(missing)} among the arrays ({', '.join(arrays)})")
    names = {"dof_names", "input_names", "patch_names"}
    if path.suffix.lower() == ".npz":
        np.savez(path, **{key: (np.array([str(v) for v in value]) if key in names else np.asarray(value))
                          for key, value in arrays.items()})
    elif path.suffix.lower() == ".mat":
        import scipy.io

        scipy.io.savemat(path, {key: (np.array([str(v) for v in value], dtype=object) if key in names
                                      else np.asarray(value)) for key, value in arrays.items()})
    else:
        raise ModelError(f"write_model_file: {path} must end in .npz or .mat")
    return path


def _header_shapes(file: Any) -> dict[str, tuple[int, ...]] | None:
    """The shapes of ``M`` and ``B`` from the file's headers, without reading the arrays
    (for the size guard); None when they cannot be told (the build then says why)."""
    try:
        form, paths = _source(file)
        shapes = {}
        if form == "mtx":
            import scipy.io

            for key in ("M", "B"):
                rows, cols = scipy.io.mminfo(str(paths[key]))[:2]
                shapes[key] = (int(rows), int(cols))
        elif form == "npz":
            with zipfile.ZipFile(paths[""]) as archive:
                for key in ("M", "B"):
                    with archive.open(f"{key}.npy") as fh:
                        version = np.lib.format.read_magic(fh)
                        read_header = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                                       else np.lib.format.read_array_header_2_0)
                        shape, _, _ = read_header(fh)
                        shapes[key] = tuple(int(s) for s in shape)
        else:
            import scipy.io

            listed = {name: shape for name, shape, _ in scipy.io.whosmat(str(paths[""]))}
            shapes = {key: tuple(int(s) for s in listed[key]) for key in ("M", "B")}
    except Exception:  # noqa: BLE001 - not sizable here; the build names the problem
        return None
    return shapes


# --------------------------------------------------------------------- validation
def _dense(value: Any, *, key: str, where: str) -> np.ndarray:
    if hasattr(value, "toarray"):
        value = value.toarray()
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ModelError(f"system.file {where}: {key} is not a numeric array") from None
    if not np.all(np.isfinite(arr)):
        bad = int(np.size(arr) - np.count_nonzero(np.isfinite(arr)))
        raise ModelError(f"system.file {where}: {key} holds {bad} NaN or infinite entries")
    return arr


def _symmetric(arr: np.ndarray, *, key: str, label: str) -> np.ndarray:
    scale = float(np.abs(arr).max()) if arr.size else 0.0
    asym = float(np.abs(arr - arr.T).max()) if arr.size else 0.0
    if asym > SYMMETRY_TOLERANCE * scale:
        raise ModelError(f"{label}: {key} is not symmetric (max |{key} - {key}^T| = {asym:.3g} is "
                         f"{asym / scale:.3g} of its largest entry; tolerance {SYMMETRY_TOLERANCE:g})")
    return symmetrize(arr)


def _definite(arr: np.ndarray, *, key: str, label: str, strict: bool) -> None:
    eig = scipy.linalg.eigvalsh(arr)
    top = float(np.abs(eig).max()) if eig.size else 0.0
    low = float(eig.min())
    if strict and not low > DEFINITENESS_TOLERANCE * top:
        raise ModelError(f"{label}: {key} is not positive definite (smallest eigenvalue {low:.3g}, largest "
                         f"{float(eig.max()):.3g}; needs > {DEFINITENESS_TOLERANCE:g} of the largest)")
    if not strict and low < -DEFINITENESS_TOLERANCE * top:
        part = " (its symmetric part)" if key == "C" else ""
        raise ModelError(f"{label}: {key}{part} is indefinite (smallest eigenvalue {low:.3g}, largest "
                         f"{float(eig.max()):.3g}; needs >= -{DEFINITENESS_TOLERANCE:g} of the largest)")


def _name_list(given: Any, *, from_file: Any, count: int, key: str) -> tuple[str, ...]:
    if given is None and from_file is not None:
        given = _names(from_file)
        key = f"the file's {key}"
    else:
        key = f"system.{key}"
    if given is None:
        return tuple(str(i) for i in range(1, count + 1))
    if isinstance(given, (str, bytes)) or not hasattr(given, "__iter__"):
        raise ModelError(f"{key} must be a list of {count} names, got {given!r}")
    names = [str(name) for name in given]
    if len(names) != count:
        raise ModelError(f"{key} must hold {count} names (one each), got {len(names)}")
    for name in names:
        if not _NAME.match(name):
            raise ModelError(f"{key}: {name!r} is not a name of letters, digits and underscores")
    if len(set(names)) != len(names):
        raise ModelError(f"{key} lists a name twice: {names}")
    return tuple(names)


class Connection(str, enum.Enum):
    """How a piezoelectric patch's electrodes are connected."""

    SHORTED = "shorted"  # V = 0: no electrical state; K is the short-circuit stiffness
    OPEN = "open"  # no current, uncharged: V = -Theta^T x / Cp, a stiffening (no state)
    SHUNT = "shunt"  # a resistor R, or R and an inductor L in series, across the electrodes
    DRIVEN = "driven"  # the voltage is an input (an ideal voltage source)


@dataclass(frozen=True)
class Patch:
    """One piezoelectric patch: ``M x'' + ... = Theta V``, charge ``Theta^T x + Cp V``.

    Parameters
    ----------
    name : str
    theta : ndarray, shape (n_dof,)
        Its column of ``Theta`` [N/V] (physical coordinates).
    capacitance : float
        ``Cp`` [F], at constant (clamped) strain.
    connection : Connection
    resistance, inductance : float or None
        The shunt's R [ohm] and L [H] (L None: a resistive shunt).
    """

    name: str
    theta: np.ndarray
    capacitance: float
    connection: Connection
    resistance: float | None = None
    inductance: float | None = None

    @property
    def states(self) -> int:
        """Electrical states: the voltage (shunt), and the shunt's current (R-L)."""
        if self.connection in (Connection.SHORTED, Connection.OPEN, Connection.DRIVEN):
            return 0
        return 2 if self.inductance is not None else 1


@dataclass(frozen=True)
class MatricesSpec:
    """A validated matrix model, in physical coordinates, and how it is to be run.

    Parameters
    ----------
    mass, stiffness, damping : ndarray, shape (n_dof, n_dof)
        Symmetric ``M`` (positive definite) and ``K`` (positive semi-definite); ``C``,
        whose symmetric part is positive semi-definite (a skew part is gyroscopic).
    influence : ndarray, shape (n_dof, n_inputs)
        ``B``.
    damping_form : DampingForm
    zeta : ndarray or None, shape (n_modes,)
        Modal damping ratios of the retained modes (modal damping only) [-].
    rayleigh : tuple or None
        ``(alpha [1/s], beta [s])``.
    omega_sq : ndarray, shape (n_dof,)
        ``omega_j^2`` of every mode, ascending [rad^2/s^2].
    modes : ndarray, shape (n_dof, n_dof)
        Mass-normalised mode shapes (columns).
    n_modes : int or None
        Retained modes (None: the physical model, every DOF).
    dof_names, input_names : tuple of str
    where : str
        The file read.
    patches : tuple of Patch
        The piezoelectric patches of ``Theta`` and ``Cp`` (empty without them).
    digest : str
        SHA-256 of the model's arrays as read (:func:`model_digest`).
    """

    mass: np.ndarray
    stiffness: np.ndarray
    damping: np.ndarray
    influence: np.ndarray
    damping_form: DampingForm
    zeta: np.ndarray | None
    rayleigh: tuple[float, float] | None
    omega_sq: np.ndarray
    modes: np.ndarray
    n_modes: int | None
    dof_names: tuple[str, ...]
    input_names: tuple[str, ...]
    where: str
    digest: str
    patches: tuple[Patch, ...] = ()

    @property
    def electrical_states(self) -> int:
        return sum(p.states for p in self.patches)

    @property
    def n_dof(self) -> int:
        return int(self.mass.shape[0])

    @property
    def n_coordinates(self) -> int:
        """Coordinates of the model that is run (DOFs, or retained modes)."""
        return self.n_dof if self.n_modes is None else self.n_modes


def _column_form(arr: np.ndarray, *, n: int) -> np.ndarray:
    """An n_dof x k matrix (``B``, ``Theta``) from a vector: numpy's 1-D array, or the
    1 x n row MATLAB (and :func:`scipy.io.savemat` of a 1-D array) writes."""
    if arr.ndim == 1 and arr.shape[0] == n:
        return arr[:, None]
    if arr.ndim == 2 and arr.shape == (1, n) and n > 1:
        return arr.T
    return arr


def model_digest(mats: Mapping[str, np.ndarray], *, n: int) -> str:
    """SHA-256 of a model's arrays as read, the runs column ``model_sha256``: for each of
    ``M``, ``K``, ``B``, ``C``, ``Theta``, ``Cp`` the file holds, its name, its shape in
    column form (``B`` and ``Theta`` n_dof x k, ``Cp`` a vector) and its float64 values
    in C order. The same arrays give the same digest from ``.npz``, ``.mat`` or ``.mtx``
    (dense or sparse, any numeric type, any memory order, a vector as a row or a column).
    """
    digest = hashlib.sha256()
    for key in ("M", "K", "B", "C", "Theta", "Cp"):
        if key not in mats:
            continue
        arr = np.asarray(mats[key], dtype=float)
        if key in ("B", "Theta"):
            arr = _column_form(arr, n=n)
        elif key == "Cp":
            arr = arr.ravel()
        digest.update(f"{key}{arr.shape}".encode())
        digest.update(np.ascontiguousarray(arr).tobytes())
    return digest.hexdigest()


def _count(value: Any, *, label: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) and not (
            isinstance(value, float) and value.is_integer()):
        raise ModelError(f"{label} must be a whole number, got {value!r}")
    return int(value)


def matrices_spec(system: MatricesSystemConfig) -> MatricesSpec:
    """Read and validate the model ``system`` names (the module docstring).

    Raises
    ------
    ModelError
        With one line naming what is wrong.
    """
    arrays, where = read_model_file(system.file)
    label = f"system.file {where}"
    mats = {key: _dense(arrays[key], key=key, where=where)
            for key in ("M", "K", "B", "C", "Theta", "Cp") if key in arrays}
    m_raw = mats["M"]
    if m_raw.ndim != 2 or m_raw.shape[0] != m_raw.shape[1] or m_raw.shape[0] == 0:
        raise ModelError(f"{label}: M must be a square n_dof x n_dof matrix, got shape {m_raw.shape}")
    n = m_raw.shape[0]
    for key in ("K", "C"):
        if key in mats and mats[key].shape != (n, n):
            raise ModelError(f"{label}: {key} has shape {mats[key].shape}, M has {(n, n)}; both must be n_dof x n_dof")
    b = _column_form(mats["B"], n=n)
    if b.ndim != 2 or b.shape[0] != n:
        raise ModelError(f"{label}: B must be n_dof x n_inputs ({n} rows, one per DOF of M), got shape {b.shape}")
    mass = _symmetric(m_raw, key="M", label=label)
    stiffness = _symmetric(mats["K"], key="K", label=label)
    _definite(mass, key="M", label=label, strict=True)
    _definite(stiffness, key="K", label=label, strict=False)
    digest = model_digest(mats, n=n)

    zeta_cfg, rayleigh_cfg = system.zeta, system.rayleigh
    given = [name for name, present in (("C in the file", "C" in mats), ("system.zeta", zeta_cfg is not None),
                                        ("system.rayleigh", rayleigh_cfg is not None)) if present]
    if len(given) != 1:
        which = f"got {' and '.join(given)}" if given else "got none (system.zeta=0 for an undamped model)"
        raise ModelError(f"system: give exactly one damping form: C in the file, system.zeta (modal damping "
                         f"ratios) or system.rayleigh=[alpha, beta]; {which}")

    omega_sq, modes = scipy.linalg.eigh(stiffness, mass)
    omega_sq = np.clip(omega_sq, 0.0, None)  # rounding of zero-frequency (rigid-body) modes
    n_modes = system.n_modes
    if n_modes is not None:
        n_modes = _count(n_modes, label="system.n_modes")
        if not 1 <= n_modes <= n:
            raise ModelError(f"system.n_modes must be between 1 and the model's {n} DOFs, got {n_modes}")
    kept = n if n_modes is None else n_modes

    zeta = rayleigh = None
    if "C" in mats:
        form = DampingForm.MATRIX
        # C as given: its skew part, if any, is gyroscopic (it does no work, v^T C v is
        # v^T sym(C) v); only its symmetric part, the dissipation, must be semi-definite.
        damping = mats["C"]
        _definite(symmetrize(damping), key="C", label=label, strict=False)
    elif zeta_cfg is not None:
        form = DampingForm.MODAL
        values = np.atleast_1d(np.asarray(float_list(np.atleast_1d(zeta_cfg), label="system.zeta")))
        if values.size == 1:
            values = np.full(kept, float(values[0]))
        elif values.size in (kept, n):
            values = values[:kept]
        else:
            raise ModelError(f"system.zeta must hold one damping ratio or one per mode ({kept}), got {values.size}")
        if np.any(values < 0):
            raise ModelError(f"system.zeta must be non-negative damping ratios, got {values.tolist()}")
        zeta = values
        # Every mode the full model has; dropped modes (with reduction) keep their own
        # coefficient out of C, which only the physical model uses.
        full = np.zeros(n)
        full[:kept] = zeta
        modal_m = mass @ modes
        damping = symmetrize(modal_m @ np.diag(2.0 * full * np.sqrt(omega_sq)) @ modal_m.T)
    else:
        form = DampingForm.RAYLEIGH
        pair = float_list(rayleigh_cfg, label="system.rayleigh") if not isinstance(rayleigh_cfg, (int, float)) \
            else np.array([float(rayleigh_cfg)])
        if pair.size != 2 or np.any(pair < 0):
            raise ModelError(f"system.rayleigh must be [alpha, beta], two non-negative numbers "
                             f"(C = alpha M + beta K), got {pair.tolist()}")
        rayleigh = (float(pair[0]), float(pair[1]))
        damping = rayleigh[0] * mass + rayleigh[1] * stiffness

    dof_names = _name_list(system.dof_names, from_file=arrays.get("dof_names"), count=n, key="dof_names")
    input_names = _name_list(system.input_names, from_file=arrays.get("input_names"),
                             count=b.shape[1], key="input_names")
    patches = _patches(mats, arrays=arrays, system=system, n=n, label=label)
    return MatricesSpec(mass=mass, stiffness=stiffness, damping=damping, influence=b, damping_form=form,
                        zeta=zeta, rayleigh=rayleigh, omega_sq=omega_sq, modes=modes, n_modes=n_modes,
                        dof_names=dof_names, input_names=input_names, where=where, digest=digest,
                        patches=patches)


def _patches(mats: Mapping[str, np.ndarray], *, arrays: Mapping[str, Any], system: MatricesSystemConfig, n: int,
             label: str) -> tuple[Patch, ...]:
    """The piezoelectric patches of the file's ``Theta`` and ``Cp`` and how each is connected."""
    config = system.patches or {}
    if "Theta" not in mats and "Cp" not in mats:
        if config:
            raise ModelError(f"system.patches: {label} holds no Theta and Cp (the patches' coupling and capacitance)")
        return ()
    if "Theta" not in mats or "Cp" not in mats:
        raise ModelError(f"{label}: give both Theta (n_dof x n_patches) [N/V] and Cp (n_patches) [F], "
                         f"got only {'Theta' if 'Theta' in mats else 'Cp'}")
    theta = _column_form(mats["Theta"], n=n)
    if theta.ndim != 2 or theta.shape[0] != n:
        raise ModelError(f"{label}: Theta must be n_dof x n_patches ({n} rows), got shape {theta.shape}")
    cp = mats["Cp"].ravel()
    if cp.size != theta.shape[1]:
        raise ModelError(f"{label}: Cp must hold one capacitance per column of Theta ({theta.shape[1]}), got {cp.size}")
    if np.any(cp <= 0):
        raise ModelError(f"{label}: every capacitance Cp must be positive [F], got {cp.tolist()}")
    names = _name_list(system.patch_names, from_file=arrays.get("patch_names"), count=cp.size,
                       key="patch_names")
    if not isinstance(config, Mapping):
        raise ModelError(f"system.patches must map patch names to their connection, got {config!r}")
    unknown = [str(key) for key in config if str(key) not in names]
    if unknown:
        raise ModelError(f"system.patches: no patch {unknown[0]!r} (patches: {', '.join(names)})")
    out = []
    for k, name in enumerate(names):
        entry = config.get(name, config.get(int(name), {}) if name.isdigit() else {}) or {}
        if not isinstance(entry, Mapping):
            raise ModelError(f"system.patches.{name} must be a mapping (connection, r, l), got {entry!r}")
        extra = set(entry) - {"connection", "r", "l"}
        if extra:
            raise ModelError(f"system.patches.{name}: unknown key {sorted(extra)[0]!r} (keys: connection, r, l)")
        try:
            connection = Connection(entry.get("connection", Connection.SHORTED.value))
        except ValueError:
            raise ModelError(f"system.patches.{name}.connection must be one of "
                             f"{', '.join(c.value for c in Connection)}, got {entry.get('connection')!r}") from None
        r_ohm, l_h = entry.get("r"), entry.get("l")
        if connection is Connection.SHUNT:
            for key, value, unit in (("r", r_ohm, "ohm"), ("l", l_h, "H")):
                if value is None and key == "l":
                    continue
                if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
                        or value <= 0:
                    raise ModelError(f"system.patches.{name}.{key} must be a positive {unit} value for a shunt, "
                                     f"got {value!r}")
        elif r_ohm is not None or l_h is not None:
            raise ModelError(f"system.patches.{name}: r and l belong to connection=shunt, not {connection.value}")
        out.append(Patch(name=name, theta=theta[:, k].copy(), capacitance=float(cp[k]), connection=connection,
                         resistance=None if r_ohm is None else float(r_ohm),
                         inductance=None if l_h is None else float(l_h)))
    return tuple(out)


# --------------------------------------------------------------------- the model
def state_names(spec: MatricesSpec) -> tuple[str, ...]:
    """The model's state names (the module docstring), then the patches' electrical states."""
    electrical = []
    for patch in spec.patches:
        if patch.states:
            electrical.append(f"patch_voltage_{patch.name}_V")
        if patch.states == 2:
            electrical.append(f"shunt_current_{patch.name}_A")
    if spec.n_modes is None:
        return (*(f"position_{d}_m" for d in spec.dof_names), *(f"velocity_{d}_m_per_s" for d in spec.dof_names),
                *electrical)
    r = range(1, spec.n_modes + 1)
    return (*(f"modal_coordinate_{j}_m_sqrt_kg" for j in r), *(f"modal_velocity_{j}_m_sqrt_kg_per_s" for j in r),
            *electrical)


def run_matrices(spec: MatricesSpec) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The second-order matrices of the model that is run, and its modes in its coordinates.

    Returns
    -------
    mass, stiffness, damping : ndarray, shape (r, r)
        Physical (``r = n_dof``) or, with reduction, modal: ``I``, ``diag(omega^2)``,
        ``Phi_r^T C Phi_r`` (``diag(2 zeta omega)`` for modal damping).
    influence : ndarray, shape (r, n_inputs)
        ``B`` or ``Phi_r^T B``.
    modes : ndarray, shape (r, r)
        Mass-normalised mode shapes in these coordinates (``Phi`` or ``I``).
    """
    if spec.n_modes is None:
        return spec.mass, spec.stiffness, spec.damping, spec.influence, spec.modes
    r = spec.n_modes
    phi = spec.modes[:, :r]
    if spec.damping_form == DampingForm.MODAL:
        damping = np.diag(2.0 * spec.zeta * np.sqrt(spec.omega_sq[:r]))
    elif spec.damping_form == DampingForm.RAYLEIGH:
        damping = np.diag(spec.rayleigh[0] + spec.rayleigh[1] * spec.omega_sq[:r])
    else:
        damping = phi.T @ spec.damping @ phi
    return np.eye(r), np.diag(spec.omega_sq[:r]), damping, phi.T @ spec.influence, np.eye(r)


def _patch_dynamics(spec: MatricesSpec, *, a: np.ndarray, b: np.ndarray, eye: np.ndarray, pos: np.ndarray,
                    vel: np.ndarray, mass: np.ndarray, r: int, m_in: int) -> list:
    """Fill the patches' rows and columns of ``a`` and ``b`` (in place) and return, per
    primitive, a function of the signal generator that builds it.

    With ``V`` the patch voltage and ``i`` the current into its electrode: the structure
    feels ``Theta V`` (``M x'' + C x' + K x = B u + Theta V``) and the electrode's charge is
    ``Theta^T x + Cp V``, so ``i = Theta^T v + Cp V'``. Open: ``i = 0`` with the electrodes
    uncharged, so ``V = -Theta^T x / Cp`` (no state: the patch stiffens the structure by
    ``Theta Theta^T / Cp``, and its charge, conserved, adds no marginal pole); shunt: ``i = -V / R``
    or, with L, ``i = -i_L``, ``L i_L' = V - R i_L``; driven: ``V`` an input (an ideal
    voltage source in parallel with Cp, which it charges: Cp's energy is the source's).
    """
    builders: list = []
    if not spec.patches:
        return builders
    thetas = np.column_stack([p.theta for p in spec.patches])
    if spec.n_modes is not None:
        thetas = spec.modes[:, :r].T @ thetas
    pulls = scipy.linalg.solve(mass, thetas, assume_a="pos")  # M^-1 Theta, (r, patches)
    row, column = 2 * r, m_in
    n_x = a.shape[0]
    for k, patch in enumerate(spec.patches):
        theta_v = thetas[:, k] @ vel  # Theta_k^T v over the signal vector
        name = f"patch_{patch.name}"
        if patch.connection is Connection.DRIVEN:
            b[r:2 * r, column] = pulls[:, k]
            voltage = eye[n_x + column]
            builders.append(lambda gen, name=name, voltage=voltage, theta_v=theta_v: Primitive.from_port(
                name=f"{name}_source", kind=Kind.SOURCE, domain="electromechanical", effort=voltage, flow=theta_v,
                description=f"voltage source driving {name}: V Theta^T v out of the source"))
            column += 1
            continue
        if patch.connection is Connection.SHORTED:
            continue
        cp = patch.capacitance
        if patch.connection is Connection.OPEN:
            theta_x = thetas[:, k] @ pos
            a[r:2 * r, :r] -= np.outer(pulls[:, k], thetas[:, k]) / cp
            builders.append(lambda gen, name=name, theta_x=theta_x, cp=cp: Primitive.storage_element(
                name=f"{name}_capacitance", domain="electrical", energy=np.outer(theta_x, theta_x) / cp,
                generator=gen, description=f"{name}'s capacitance, open: 1/2 Cp V^2 = 1/2 (Theta^T x)^2 / Cp"))
            builders.append(lambda gen, name=name, theta_x=theta_x, theta_v=theta_v, cp=cp: Primitive.from_port(
                name=f"{name}_coupling", kind=Kind.COUPLING, domain="electromechanical", effort=-theta_x / cp,
                flow=-theta_v, description=f"{name}: power converted from the structure into its electrodes, "
                                           "-V Theta^T v"))
            continue
        v_row = row
        voltage = eye[v_row]
        a[r:2 * r, v_row] = pulls[:, k]
        a[v_row, r:2 * r] = -thetas[:, k] / cp
        builders.append(lambda gen, name=name, voltage=voltage, cp=cp: Primitive.storage_element(
            name=f"{name}_capacitance", domain="electrical", energy=cp * np.outer(voltage, voltage), generator=gen,
            description=f"{name}'s capacitance: 1/2 Cp V^2"))
        builders.append(lambda gen, name=name, voltage=voltage, theta_v=theta_v: Primitive.from_port(
            name=f"{name}_coupling", kind=Kind.COUPLING, domain="electromechanical", effort=voltage, flow=-theta_v,
            description=f"{name}: power converted from the structure into its electrodes, -V Theta^T v"))
        if patch.connection is Connection.SHUNT and patch.inductance is None:
            a[v_row, v_row] = -1.0 / (patch.resistance * cp)
            builders.append(lambda gen, name=name, voltage=voltage, res=patch.resistance: Primitive.from_port(
                name=f"{name}_shunt_resistor", kind=Kind.DISSIPATOR, domain="electrical", effort=voltage,
                flow=voltage / res, description=f"{name}'s shunt resistor: V^2 / R"))
        elif patch.connection is Connection.SHUNT:
            i_row = v_row + 1
            current = eye[i_row]
            a[v_row, i_row] = -1.0 / cp
            a[i_row, v_row] = 1.0 / patch.inductance
            a[i_row, i_row] = -patch.resistance / patch.inductance
            builders.append(lambda gen, name=name, current=current, ind=patch.inductance: Primitive.storage_element(
                name=f"{name}_shunt_inductor", domain="electrical", energy=ind * np.outer(current, current),
                generator=gen, description=f"{name}'s shunt inductor: 1/2 L i^2"))
            builders.append(lambda gen, name=name, current=current, res=patch.resistance: Primitive.from_port(
                name=f"{name}_shunt_resistor", kind=Kind.DISSIPATOR, domain="electrical", effort=res * current,
                flow=current, description=f"{name}'s shunt resistor: R i^2"))
        row += patch.states
    return builders


def matrices_model(spec: MatricesSpec) -> PlantModel:
    """The plant and its primitives (the module docstring), every one a quadratic form
    derived from ``M``, ``K``, ``C`` and ``B``.

    Returns
    -------
    PlantModel
        ``A = [[0, I], [-M^-1 K, -M^-1 C]]``, ``B = [[0], [M^-1 B]]`` in the coordinates
        that are run.
    """
    mass, stiffness, damping, influence, modes = run_matrices(spec)
    r, m_in = mass.shape[0], influence.shape[1]
    solved = scipy.linalg.solve(mass, np.hstack([stiffness, damping, influence]), assume_a="pos")
    n_el = spec.electrical_states
    driven = [p for p in spec.patches if p.connection is Connection.DRIVEN]
    n_x, n_u = 2 * r + n_el, m_in + len(driven)
    a = np.zeros((n_x, n_x))
    a[:r, r:2 * r] = np.eye(r)
    a[r:2 * r, :r] = -solved[:, :r]
    a[r:2 * r, r:2 * r] = -solved[:, r:2 * r]
    b = np.zeros((n_x, n_u))
    b[r:2 * r, :m_in] = solved[:, 2 * r:]
    size = n_x + n_u
    eye = np.eye(size)
    pos, vel = eye[:r], eye[r:2 * r]  # rows: x = pos @ s, v = vel @ s
    patch_prims = _patch_dynamics(spec, a=a, b=b, eye=eye, pos=pos, vel=vel, mass=mass, r=r, m_in=m_in)
    generator = np.zeros((size, size))
    generator[:n_x, :n_x] = a
    generator[:n_x, n_x:] = b

    def storage(name: str, matrix: np.ndarray, rows: np.ndarray, what: str) -> Primitive:
        return Primitive.storage_element(name=name, domain="mechanical", energy=rows.T @ matrix @ rows,
                                         generator=generator, description=what)

    kinetic = storage("kinetic_energy", mass, vel, "inertia of the whole model: 1/2 v^T M v")
    strain = storage("strain_energy", stiffness, pos, "stiffness of the whole model: 1/2 x^T K x")
    # The DOFs' damping forces C v against their velocities: sum_i (C v)_i v_i.
    dissipation = Primitive(name="damping", kind=Kind.DISSIPATOR, domain="mechanical",
                            power=symmetrize((damping @ vel).T @ vel),
                            description="damping of the whole model: v^T C v")
    forces = [
        Primitive.from_port(name=f"force_{name}", kind=Kind.SOURCE, domain="mechanical", effort=eye[n_x + j],
                            flow=influence[:, j] @ vel,
                            description=f"effort source {name}: u_{j + 1} (B[:, {j}]^T v) out of the source")
        for j, name in enumerate(spec.input_names)
    ]
    if spec.damping_form != DampingForm.MODAL:
        primitives = (kinetic, strain, dissipation, *forces)
    else:
        # Per mode: q_j = phi_j^T M x, qdot_j = phi_j^T M v; the whole model's terms
        # are their sums (M = M Phi Phi^T M, K = M Phi W^2 Phi^T M, C likewise).
        psi = (mass @ modes).T  # (r, r): q = psi @ x
        omega_sq = spec.omega_sq[:r]
        per_mode = []
        for j in range(r):
            q, qdot = psi[j] @ pos, psi[j] @ vel
            rate = 2.0 * spec.zeta[j] * math.sqrt(omega_sq[j])
            per_mode += [
                Primitive.storage_element(name=f"kinetic_mode_{j + 1}", domain="mechanical",
                                          energy=np.outer(qdot, qdot), generator=generator,
                                          description=f"mode {j + 1}: 1/2 qdot_{j + 1}^2"),
                Primitive.storage_element(name=f"strain_mode_{j + 1}", domain="mechanical",
                                          energy=omega_sq[j] * np.outer(q, q), generator=generator,
                                          description=f"mode {j + 1}: 1/2 omega_{j + 1}^2 q_{j + 1}^2"),
                Primitive.from_port(name=f"damping_mode_{j + 1}", kind=Kind.DISSIPATOR, domain="mechanical",
                                    effort=rate * qdot, flow=qdot,
                                    description=f"mode {j + 1}: 2 zeta_{j + 1} omega_{j + 1} qdot_{j + 1}^2"),
            ]
        aggregates = [Primitive(name=p.name, kind=Kind.AGGREGATE, domain=p.domain, power=p.power,
                                description=p.description + " (the sum of the modes')")
                      for p in (kinetic, strain, dissipation)]
        primitives = (*per_mode, *aggregates, *forces)
    primitives = (*primitives, *(build(generator) for build in patch_prims))
    return PlantModel(
        name="matrices",
        a=a,
        b=b,
        state_names=state_names(spec),
        input_names=(*(f"force_{name}_N" for name in spec.input_names),
                     *(f"voltage_{p.name}_V" for p in driven)),
        primitives=primitives,
        parameters={
            "model_file": spec.where,
            "model_sha256": spec.digest,
            "n_dof": spec.n_dof,
            "n_inputs": int(spec.influence.shape[1]),
            "n_modes_retained": spec.n_coordinates if spec.n_modes is not None else None,
            "damping_form": spec.damping_form.value,
            "modal_damping_ratios": None if spec.zeta is None else spec.zeta.tolist(),
            "rayleigh_alpha_per_s": None if spec.rayleigh is None else spec.rayleigh[0],
            "rayleigh_beta_s": None if spec.rayleigh is None else spec.rayleigh[1],
            "dof_names": list(spec.dof_names),
            "input_names": list(spec.input_names),
            "natural_frequencies_Hz": (np.sqrt(spec.omega_sq[:spec.n_coordinates]) / (2 * math.pi)).tolist(),
            "patch_names": [p.name for p in spec.patches] or None,
            "patch_connections": [p.connection.value for p in spec.patches] or None,
            "patch_capacitances_F": [p.capacitance for p in spec.patches] or None,
        },
    )


# --------------------------------------------------------------------- initial state
@dataclass(frozen=True)
class InitialState:
    """The run's state and what the reduction dropped of the asked one.

    Parameters
    ----------
    x0 : ndarray, shape (2 r,)
        In the run coordinates.
    energy_J : float
        Energy of the asked physical state, 1/2 v^T M v + 1/2 x^T K x [J].
    dropped_J : float
        Energy of its components on the dropped modes [J] (0 without reduction).
    """

    x0: np.ndarray
    energy_J: float
    dropped_J: float


def initial_state(*, spec: MatricesSpec, ic: MatricesInitialConfig) -> InitialState:
    """The initial state named by ``ic`` (``x0`` or ``mode`` with ``amplitude``).

    Raises
    ------
    SimulationError
        With one line: several or no choices, a mode out of range, a wrong ``x0``
        length (an ``ic`` of another system is refused by its keys,
        :func:`pipeline.study.spec.ic_block`).
    """
    n = spec.n_dof
    electrical = np.zeros(spec.electrical_states)
    given = [key for key in IC_CHOICES if getattr(ic, key) is not None]
    if not given:
        raise SimulationError(f"ic {ic.name!r}: give ic.x0 (the whole state, {2 * n} values "
                              f"[x m, v m/s]) or ic.mode with ic.amplitude [m] (ic=matrices)")
    if len(given) > 1:
        raise SimulationError("ic: give only one of mode and x0 (set the other to null, e.g. ic.mode=null)")
    if given[0] == "x0":
        full = float_list(ic.x0, label="ic.x0")
        n_el = spec.electrical_states
        if full.size == 2 * n + n_el and n_el:
            full, electrical = full[:2 * n], full[2 * n:]
        if full.shape != (2 * n,):
            also = f", or {2 * n + n_el} with the patches' electrical states" if n_el else ""
            raise SimulationError(f"ic.x0 must hold {2 * n} values (x then v of the {n} DOFs{also}), "
                                  f"got {full.size}")
    else:
        try:
            number = _count(ic.mode, label="ic.mode")
        except ModelError as exc:
            raise SimulationError(str(exc)) from None
        if not 1 <= number <= spec.n_coordinates:
            raise SimulationError(f"ic.mode must be between 1 and {spec.n_coordinates} (the model's modes), "
                                  f"got {number}")
        size = ic.amplitude
        if size is None or isinstance(size, bool) or not isinstance(size, (int, float)) or not math.isfinite(size):
            raise SimulationError(f"ic.amplitude must be a finite displacement [m] with ic.mode, got {size}")
        shape = spec.modes[:, number - 1]
        full = np.zeros(2 * n)
        full[:n] = float(size) * shape / shape[np.argmax(np.abs(shape))]
    x, v = full[:n], full[n:]
    energy = 0.5 * float(v @ spec.mass @ v) + 0.5 * float(x @ spec.stiffness @ x)
    at = 0
    for patch in spec.patches:  # the electrical states' energy (Cp V^2 / 2, L i^2 / 2)
        if patch.states:
            energy += 0.5 * patch.capacitance * float(electrical[at]) ** 2
        if patch.states == 2:
            energy += 0.5 * patch.inductance * float(electrical[at + 1]) ** 2
        at += patch.states
    if spec.n_modes is None:
        return InitialState(x0=np.concatenate([full, electrical]), energy_J=energy, dropped_J=0.0)
    psi = (spec.mass @ spec.modes).T  # every mode's coordinate of a physical state
    q, qdot = psi @ x, psi @ v
    r = spec.n_modes
    dropped = 0.5 * float(np.sum(qdot[r:] ** 2) + np.sum(spec.omega_sq[r:] * q[r:] ** 2))
    return InitialState(x0=np.concatenate([q[:r], qdot[:r], electrical]), energy_J=energy, dropped_J=dropped)


# --------------------------------------------------------------------- the plug-in
@dataclass(frozen=True)
class MatricesContext:
    """What :meth:`MatricesSystem.postprocess` and the disturbances need."""

    spec: MatricesSpec
    initial: InitialState


class MatricesSystem:
    """A structure from its matrices as a :class:`~pipeline.systems.base.System`."""

    name = "matrices"
    config_schema = MatricesSystemConfig
    ic_schema = MatricesInitialConfig
    default_design = "dlqr"
    run_fields = (
        RunField("model_file", FieldType.TEXT, "the model file (or .mtx files) read"),
        RunField("model_sha256", FieldType.TEXT, "SHA-256 of the model's arrays as read (M, K, B, C, Theta, Cp; "
                 "the same from .npz, .mat and .mtx)"),
        RunField("n_dof", FieldType.INT, "degrees of freedom of the model file"),
        RunField("n_inputs", FieldType.INT, "inputs: the columns of B"),
        RunField("n_modes_retained", FieldType.INT, "modes kept by the modal reduction (null: none)"),
        RunField("damping_form", FieldType.TEXT, "matrix (C in the file), modal (zeta) or rayleigh"),
        RunField("modal_damping_ratios", FieldType.FLOAT_LIST, "modal damping ratios of the run's modes [-]"),
        RunField("rayleigh_alpha_per_s", FieldType.FLOAT, "Rayleigh mass coefficient alpha [1/s]"),
        RunField("rayleigh_beta_s", FieldType.FLOAT, "Rayleigh stiffness coefficient beta [s]"),
        RunField("dof_names", FieldType.TEXT_LIST, "names of the DOFs"),
        RunField("input_names", FieldType.TEXT_LIST, "names of the inputs (columns of B)"),
        RunField("natural_frequencies_Hz", FieldType.FLOAT_LIST, "undamped natural frequencies [Hz]"),
        RunField("patch_names", FieldType.TEXT_LIST, "piezoelectric patches (columns of Theta)"),
        RunField("patch_connections", FieldType.TEXT_LIST, "each patch's connection: shorted, open, shunt, driven"),
        RunField("patch_capacitances_F", FieldType.FLOAT_LIST, "each patch's capacitance Cp [F]"),
        RunField("dropped_initial_energy_J", FieldType.FLOAT,
                 "energy of the initial state on the modes the reduction dropped [J]"),
        RunField("dropped_initial_energy_fraction", FieldType.FLOAT,
                 "the same, as a fraction of the initial state's energy [-]"),
    )
    stage_tables: dict = {}
    #: Legend labels and colours of the whole-model terms, in the colours of the SMD's
    #: mass, spring and damper; per-mode terms, forces and patches are drawn under their
    #: names in colours made from them (analysis.plots.style).
    display = {
        "kinetic_energy": PrimitiveDisplay(label="kinetic energy (M)", color="#9467bd"),
        "strain_energy": PrimitiveDisplay(label="strain energy (K)", color="#2ca02c"),
        "damping": PrimitiveDisplay(label="damping (C)", color="#1f77b4"),
    }

    def size_hint(self, *, system: MatricesSystemConfig) -> dict | None:
        """Sizes for the study's memory guard, from the file's headers (no array read):
        the dense DOF-sized matrices building takes and the run's states, inputs and
        channels; None when the file cannot be sized (the build then names why)."""
        shapes = _header_shapes(system.file)
        if not shapes or len(shapes["M"]) != 2 or len(shapes["B"]) not in (1, 2):
            return None
        n = shapes["M"][0]
        m_in = shapes["B"][1] if len(shapes["B"]) == 2 else 1
        kept = system.n_modes
        r = kept if isinstance(kept, int) and not isinstance(kept, bool) and 1 <= kept <= n else n
        channels = (3 * r + 3 if system.zeta is not None else 3) + m_in
        signal = 2 * r + m_in
        # Each channel's power (and energy) matrix over the signal vector.
        return {"states": 2 * r, "inputs": m_in, "channels": channels,
                "model_bytes": 8 * (DOF_MATRICES * n * n + 2 * channels * signal * signal)}

    def build(self, *, system: MatricesSystemConfig, ic: MatricesInitialConfig) -> SystemParts:
        spec = matrices_spec(system)
        initial = initial_state(spec=spec, ic=ic)
        (choice,) = [key for key in IC_CHOICES if getattr(ic, key) is not None]
        ic_name = recorded_ic_name(name=ic.name, choice=choice, option_choices=IC_OPTION_CHOICES)
        return SystemParts(model=matrices_model(spec), x0=initial.x0, ic_name=ic_name,
                           context=MatricesContext(spec=spec, initial=initial))

    def postprocess(self, *, parts: SystemParts, loop_energy: Any, trajectory: Any, ledger: Any) -> PostProcessed:
        """The energy the modal reduction dropped from the asked initial state."""
        context: MatricesContext = parts.context
        if context.spec.n_modes is None:
            return PostProcessed(ledger=ledger)
        initial = context.initial
        fraction = initial.dropped_J / initial.energy_J if initial.energy_J > 0 else 0.0
        note = (f"modal reduction to {context.spec.n_modes} of {context.spec.n_dof} modes dropped "
                f"{initial.dropped_J:.6g} J of the initial state's {initial.energy_J:.6g} J ({fraction:.3g})")
        return PostProcessed(ledger=ledger, notes=[note],
                             run_fields={"dropped_initial_energy_J": initial.dropped_J,
                                         "dropped_initial_energy_fraction": fraction})

    def disturbance_inputs(self, *, disturbance: DisturbanceConfig, parts: SystemParts) -> DisturbanceInputs:
        """An external force on each DOF, ``dof_<name>`` [N]: column ``i`` of ``E`` is
        ``M^-1 e_i`` in the velocity rows (``Phi_r^T e_i`` with reduction), at that DOF's
        velocity."""
        spec: MatricesSpec = parts.context.spec
        n, r = spec.n_dof, spec.n_coordinates
        size = parts.model.n_states
        matrix = np.zeros((size, n))
        velocity = np.zeros((n, size))
        if spec.n_modes is None:
            matrix[r:2 * r, :] = scipy.linalg.solve(spec.mass, np.eye(n), assume_a="pos")
            velocity[:, r:2 * r] = np.eye(n)
        else:
            phi = spec.modes[:, :r]
            matrix[r:2 * r, :] = phi.T
            velocity[:, r:2 * r] = phi
        return DisturbanceInputs(names=tuple(f"dof_{d}" for d in spec.dof_names), matrix=matrix, velocity=velocity)


SYSTEM = MatricesSystem()

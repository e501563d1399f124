"""Working-point files: what a bench records, and apart from it what only a simulator knows.

A working point is two files side by side (book chapter "Data"):

* ``NAME.npz`` — the **bench file**: exactly the channels a test cell records, plus a
  JSON metadata string. Estimators and ``vsensor estimate`` open this file only, through
  :func:`load_bench`.
* ``NAME.truth.npz`` — the **truth file**: all six cylinder pressures, the true speed of
  every node and the test cell's true parameters. Only the test cell writes it and only
  metrics / ``vsensor score`` read it, through :func:`load_truth`.

Units are SI: s, rad, rad/s, Pa, N m, and °C for temperatures (named ``..._degC``).
Crank angle 0 deg = cylinder 1 at firing TDC.

This module holds the in-memory containers; reading, writing and validation are
implemented below them.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vsensor.errors import DataError, VsensorError
from vsensor.io.atomic import (
    _check_writable,
    _commit,
    _json_roundtrip,
    _meta_to_json,
    _remove_quietly,
    _write_temp,
)
from vsensor.spec import EngineSpec, SpecError
from vsensor.io import plausibility as _plausibility

__all__ = [
    "FORMAT_VERSION",
    "BenchData",
    "TruthData",
    "SUPPORTED_VERSIONS",
    "BENCH_CHANNELS",
    "BENCH_COMPRESS",
    "TRUTH_COMPRESS",
    "TRUTH_CHANNELS",
    "working_point_name",
    "truth_path_for",
    "as_npz_path",
    "save_bench",
    "save_truth",
    "save_working_point",
    "read_meta",
    "load_bench",
    "load_bench_sha256",
    "load_truth",
    "validate_bench",
    "validate_truth",
    "summary",
    "missing_channels",
    "OPTIONAL_EMPTY",
    "OPTIONAL_ABSENT",
]


#: Version string written into every file's metadata; the loader rejects unknown versions.
FORMAT_VERSION = "1.0"


@dataclass
class BenchData:
    """The channels a test bench records at one stationary working point.

    Attributes
    ----------
    meta : dict
        JSON-serialisable metadata: ``format_version``, ``engine`` (nominal EngineSpec as a
        dict), ``setpoint`` ({``rpm``, ``load``}), ``n_cycles``, ``seed``, ``sensors``
        (description of each wheel, the counter clock [Hz], jitter, transducers), ``source``.
    optical_edge_times : ndarray, shape (M,)
        Counter time stamps [s] of every edge of the 0.5 deg optical marker disk
        (720 edges per revolution), strictly increasing, quantised to the counter clock.
    optical_first_edge_deg : float
        Crank angle [deg] of the first optical edge (the disk has an index mark at
        cylinder 1's TDC, so the bench knows this).
    inductive_edge_times : ndarray, shape (K,)
        Counter time stamps [s] of every tooth edge of the production 6 deg wheel with two
        missing teeth (58 edges per revolution); the gap must be found from the data.
        ``meta["sensors"]["inductive"]["gap_end_deg"]`` is the crank angle (mod 360 deg) of
        the first edge after the gap.
    cam_pulse_times : ndarray, shape (C,)
        Time stamps [s] of the camshaft phase sensor, one pulse per engine cycle at crank
        angle ``meta["sensors"]["cam"]["pulse_deg"]`` (0–720 deg); resolves which crank
        revolution holds cylinder 1's firing TDC when only the inductive wheel is used.
    pressure_angle_deg : ndarray, shape (N,)
        Crank angle [deg] of the pressure samples: 0.1 deg steps from 0 over all cycles.
    pressure : dict[int, ndarray]
        Measured cylinder pressure [Pa] keyed by cylinder number (1 and 6 on the bench),
        each shape (N,), with transducer offset and noise (pegging needed).
    intake_pressure : ndarray, shape (N,)
        Intake-manifold pressure [Pa] on the same 0.1 deg grid.
    exhaust_pressure : ndarray, shape (N,)
        Exhaust-manifold pressure [Pa] on the same 0.1 deg grid.
    brake_torque : ndarray, shape (n_cycles,)
        Cycle-averaged brake torque from the dynamometer [N m].
    oil_temp_degC : ndarray, shape (n_cycles,)
        Cycle-averaged oil temperature [°C].
    coolant_temp_degC : ndarray, shape (n_cycles,)
        Cycle-averaged coolant temperature [°C].
    path : str or None
        The file the data were loaded from (None for data built in memory); names the
        data in messages.
    warnings : tuple of str
        Plausibility warnings of the loader (:mod:`vsensor.io.plausibility`): suspicious
        but possible values, shown by ``vsensor check`` and recorded in estimates.
    """

    meta: dict
    optical_edge_times: np.ndarray
    optical_first_edge_deg: float
    inductive_edge_times: np.ndarray
    cam_pulse_times: np.ndarray
    pressure_angle_deg: np.ndarray
    pressure: dict
    intake_pressure: np.ndarray
    exhaust_pressure: np.ndarray
    brake_torque: np.ndarray
    oil_temp_degC: np.ndarray
    coolant_temp_degC: np.ndarray
    path: str | None = None
    warnings: tuple = ()

    @property
    def spec(self) -> EngineSpec:
        """The nominal engine specification stored in the metadata [-] (its fields in SI units)."""
        return EngineSpec.from_dict(self.meta["engine"])

    @property
    def rpm(self) -> float:
        """Speed setpoint [RPM]."""
        return float(self.meta["setpoint"]["rpm"])

    @property
    def load(self) -> float:
        """Load setpoint as a fraction of full-load torque at this speed [-] (0.5 = 50 %)."""
        return float(self.meta["setpoint"]["load"])

    @property
    def n_cycles(self) -> int:
        """Number of recorded engine cycles [-]."""
        return int(self.meta["n_cycles"])


@dataclass
class TruthData:
    """What only the simulator knows about a working point (never given to estimators).

    Attributes
    ----------
    meta : dict
        ``format_version``, ``true_engine`` (the test cell's true parameters, a dict),
        ``testcell`` (dyno, coupling, controller, combustion settings), per-cylinder
        fuel/timing variations, ``seed``.
    pressure_angle_deg : ndarray, shape (N,)
        The bench file's 0.1 deg grid.
    pressures : ndarray, shape (n_cyl, N)
        True cylinder pressures [Pa] of all cylinders (no offset, no noise).
    time : ndarray, shape (T,)
        Simulation output time grid [s].
    node_angle : ndarray, shape (n_nodes, T)
        True angle of every node [rad] (torsional nodes, then dyno).
    node_speed : ndarray, shape (n_nodes, T)
        True angular speed of every node [rad/s].
    gas_torque : ndarray, shape (n_cyl, N)
        True gas torque of each cylinder [N m] on the pressure grid (Eq. 2.1 at the
        throw's own angle is not the flywheel angle; this uses the flywheel angle grid).
    extra : dict[str, ndarray]
        Further arrays of the simulator, by name (stored as ``extra_<name>``; units as the
        test cell documents them).
    path : str or None
        The file the data were loaded from (None for data built in memory).
    """

    meta: dict
    pressure_angle_deg: np.ndarray
    pressures: np.ndarray
    time: np.ndarray
    node_angle: np.ndarray
    node_speed: np.ndarray
    gas_torque: np.ndarray
    extra: dict = field(default_factory=dict)
    path: str | None = None


#: Format versions this module can read. Version "1.0" is the one described in the book.
SUPPORTED_VERSIONS = ("1.0",)


#: Bench-file channels: key -> (kind, unit, meaning). ``kind`` is "edges" (strictly
#: increasing time stamps), "scalar", "grid" (strictly increasing angle grid),
#: "on_grid" (one value per pressure-grid sample) or "per_cycle" (one value per cycle).
#: The measured cylinder pressures are stored as ``pressure_cyl{N}`` ("on_grid", Pa).
BENCH_CHANNELS: dict[str, tuple[str, str, str]] = {
    "optical_edge_times": ("edges", "s", "time stamp of every edge of the 0.5 deg optical marker disk"),
    "optical_first_edge_deg": ("scalar", "deg", "crank angle of the first optical edge"),
    "inductive_edge_times": ("edges", "s", "time stamp of every tooth edge of the 60-2 inductive wheel"),
    "cam_pulse_times": ("edges", "s", "time stamp of every camshaft phase-sensor pulse"),
    "pressure_angle_deg": ("grid", "deg", "crank angle of every pressure / manifold sample"),
    "intake_pressure": ("on_grid", "Pa", "intake-manifold pressure"),
    "exhaust_pressure": ("on_grid", "Pa", "exhaust-manifold pressure"),
    "brake_torque": ("per_cycle", "N m", "cycle-averaged dynamometer brake torque"),
    "oil_temp_degC": ("per_cycle", "degC", "cycle-averaged oil temperature"),
    "coolant_temp_degC": ("per_cycle", "degC", "cycle-averaged coolant temperature"),
}


#: Channels that may be empty arrays (shape (0,)): a bench without that sensor. At least
#: one crank wheel (optical disk or inductive wheel) must be recorded; a production engine
#: has the inductive 60-2 wheel alone. What a consumer assumes in place of a
#: missing channel: :data:`vsensor.signals.channels.SUBSTITUTES`.
OPTIONAL_EMPTY = ("optical_edge_times", "inductive_edge_times", "cam_pulse_times",
                  "intake_pressure", "exhaust_pressure", "brake_torque", "oil_temp_degC",
                  "coolant_temp_degC")


#: Optional channels that may also be left out of the file altogether (read as empty), and
#: the optical disk's index angle (read as 0 without an optical disk).
OPTIONAL_ABSENT = ("intake_pressure", "exhaust_pressure", "brake_torque", "oil_temp_degC",
                   "coolant_temp_degC")


#: Truth-file arrays: key -> (expected ndim, unit, meaning). Additional arrays of
#: ``TruthData.extra`` are stored as ``extra_<name>``.
TRUTH_CHANNELS: dict[str, tuple[int, str, str]] = {
    "pressure_angle_deg": (1, "deg", "the bench file's pressure grid"),
    "pressures": (2, "Pa", "true pressure of every cylinder, shape (n_cyl, N)"),
    "time": (1, "s", "simulation output time grid, shape (T,)"),
    "node_angle": (2, "rad", "true angle of every node, shape (n_nodes, T)"),
    "node_speed": (2, "rad/s", "true angular speed of every node, shape (n_nodes, T)"),
    "gas_torque": (2, "N m", "true gas torque of every cylinder, shape (n_cyl, N)"),
}


_PRESSURE_KEY = re.compile(r"^pressure_cyl(\d+)$")


_TRUTH_SUFFIX = ".truth.npz"


# ----------------------------------------------------------------------------- names
def working_point_name(rpm: float, load: float) -> str:
    """File stem of a working point, e.g. ``working_point_name(800, 0.5) == "wp_0800rpm_050pct"``.

    ``rpm`` is the speed setpoint [RPM], ``load`` the load setpoint as a fraction of
    full-load torque [-] (0–1); both are rounded to integers (RPM, percent).

    Parameters
    ----------
    rpm : float
        Speed setpoint [RPM], > 0.
    load : float
        Load setpoint as a fraction of full-load torque [-], 0–1.

    Returns
    -------
    str
        The stem ``wp_<rpm>rpm_<percent>pct`` (no suffix).

    Raises
    ------
    VsensorError
        ``rpm`` not a positive number or ``load`` outside 0–1.
    """
    rpm = float(rpm)
    load = float(load)
    if not (math.isfinite(rpm) and rpm > 0):
        raise VsensorError(f"rpm must be a positive number, got {rpm!r}")
    if not (math.isfinite(load) and 0.0 <= load <= 1.0 + 1e-9):
        raise VsensorError(f"load must be a fraction 0..1 of full load, got {load!r}")
    return f"wp_{int(round(rpm)):04d}rpm_{int(round(load * 100)):03d}pct"


def as_npz_path(path) -> Path:
    """The bench file path of ``path``: ``.npz`` appended unless it ends so already.

    Parameters
    ----------
    path : str or Path
        A bench file name, with or without ``.npz``.

    Returns
    -------
    Path
        The path ending in ``.npz``.
    """
    p = Path(path)
    if not p.name.endswith(".npz"):
        p = p.with_name(p.name + ".npz")
    return p


#: Kept for code that imported the old private name; use :func:`as_npz_path`.
_as_npz_path = as_npz_path


def truth_path_for(bench_path) -> Path:
    """The truth file that belongs to a bench file: ``NAME.npz`` -> ``NAME.truth.npz``.

    A path that already ends in ``.truth.npz`` is returned unchanged; a path without the
    ``.npz`` suffix gets ``.truth.npz`` appended.

    Parameters
    ----------
    bench_path : str or Path
        The bench file ``NAME.npz`` (or ``NAME``, or already the truth file).

    Returns
    -------
    Path
        The truth file ``NAME.truth.npz``.
    """
    p = Path(bench_path)
    if p.name.endswith(_TRUTH_SUFFIX):
        return p
    if p.name.endswith(".npz"):
        return p.with_name(p.name[: -len(".npz")] + _TRUTH_SUFFIX)
    return p.with_name(p.name + _TRUTH_SUFFIX)


# ----------------------------------------------------------------------------- writing
def _bench_arrays(bench: BenchData) -> dict[str, np.ndarray]:
    arrays = {
        "optical_edge_times": bench.optical_edge_times,
        "optical_first_edge_deg": bench.optical_first_edge_deg,
        "inductive_edge_times": bench.inductive_edge_times,
        "cam_pulse_times": bench.cam_pulse_times,
        "pressure_angle_deg": bench.pressure_angle_deg,
        "intake_pressure": bench.intake_pressure,
        "exhaust_pressure": bench.exhaust_pressure,
        "brake_torque": bench.brake_torque,
        "oil_temp_degC": bench.oil_temp_degC,
        "coolant_temp_degC": bench.coolant_temp_degC,
    }
    for cyl, p in sorted((bench.pressure or {}).items()):
        arrays[f"pressure_cyl{int(cyl)}"] = p
    return {k: np.asarray(v) for k, v in arrays.items()}


def bench_arrays(bench: BenchData) -> dict[str, np.ndarray]:
    """Every channel of a bench as its file stores it, keyed by file key.

    Parameters
    ----------
    bench : BenchData
        The bench channels (SI units).

    Returns
    -------
    dict
        ``{key: array}`` in :data:`BENCH_CHANNELS` order, then ``pressure_cyl{N}`` [Pa] by
        cylinder (keys matching :data:`PRESSURE_KEY`).
    """
    return _bench_arrays(bench)


#: The file key of a measured cylinder pressure, ``pressure_cyl{N}`` (group 1: N, 1-based).
PRESSURE_KEY = _PRESSURE_KEY


def _truth_arrays(truth: TruthData) -> dict[str, np.ndarray]:
    arrays = {k: np.asarray(getattr(truth, k)) for k in TRUTH_CHANNELS}
    for name, value in (truth.extra or {}).items():
        arrays[f"extra_{name}"] = np.asarray(value)
    return arrays


#: Bench files are written uncompressed: ``vsensor estimate`` reads ~200 kB per engine
#: cycle, which zlib inflates in ~1 ms (the whole estimate's budget at 100x real time,
#: 1900 RPM) but a stored member reads in ~0.05 ms with its CRC. Truth files (read by the
#: metrics only) stay deflated. Both are the same format: readers take either.
BENCH_COMPRESS = False

#: Truth files are deflated (:data:`BENCH_COMPRESS`).
TRUTH_COMPRESS = True


def save_bench(bench: BenchData, path, overwrite: bool = False, compress: bool = BENCH_COMPRESS) -> Path:
    """Validate ``bench`` and write it atomically to ``path`` (``.npz`` appended if missing).

    The file is written to a temporary file in the same directory and moved into place
    with ``os.replace``, so a reader never sees a half-written file. An existing file
    raises :class:`FileExistsError` unless ``overwrite=True``. Returns the path written.

    Parameters
    ----------
    bench : BenchData
        The channels and metadata to write (checked as :func:`load_bench` checks a file).
    path : str or Path
        The bench file ``NAME.npz``; a ``.truth.npz`` name is refused.
    overwrite : bool, optional
        Replace an existing file (default False: refuse).
    compress : bool, optional
        Deflate the arrays (default :data:`BENCH_COMPRESS`, False: stored, read fastest).

    Returns
    -------
    Path
        The bench file written.

    Raises
    ------
    FileExistsError
        The file exists and ``overwrite`` is false.
    vsensor.errors.DataError
        ``bench`` fails the loader's checks.
    """
    path = _as_npz_path(path)
    if path.name.endswith(_TRUTH_SUFFIX):
        raise VsensorError(f"{path}: a bench file may not end in {_TRUTH_SUFFIX}")
    _check_writable([path], overwrite)
    arrays, meta = _validated_bench_content(bench, path)
    tmp = _write_temp(path, arrays, _meta_to_json(meta, path), compress)
    _commit([(tmp, path)], overwrite)
    return path


def save_truth(truth: TruthData, path, overwrite: bool = False, compress: bool = TRUTH_COMPRESS) -> Path:
    """Validate ``truth`` and write it atomically to the truth file of ``path``.

    ``path`` may be the bench path (``NAME.npz``) or the truth path (``NAME.truth.npz``).
    Returns the truth path written.

    Parameters
    ----------
    truth : TruthData
        The simulator's data to write (checked as :func:`load_truth` checks a file).
    path : str or Path
        The bench path ``NAME.npz`` or the truth path ``NAME.truth.npz``.
    overwrite : bool, optional
        Replace an existing file (default False: refuse).
    compress : bool, optional
        Deflate the arrays (default :data:`TRUTH_COMPRESS`, True).

    Returns
    -------
    Path
        The truth file written, ``NAME.truth.npz``.

    Raises
    ------
    FileExistsError
        The file exists and ``overwrite`` is false.
    vsensor.errors.DataError
        ``truth`` fails the loader's checks.
    """
    path = truth_path_for(_as_npz_path(path))
    _check_writable([path], overwrite)
    arrays, meta = _validated_truth_content(truth, path)
    tmp = _write_temp(path, arrays, _meta_to_json(meta, path), compress)
    _commit([(tmp, path)], overwrite)
    return path


def save_working_point(bench: BenchData, truth: TruthData | None, path, overwrite: bool = False,
                       compress: bool | None = None) -> tuple[Path, Path | None]:
    """Write a working point: ``NAME.npz`` (bench) and ``NAME.truth.npz`` (truth).

    Both are validated first, written to temporary files in the target directory and then
    moved into place (truth first, bench last: a bench file that exists always has its
    complete truth file beside it; with ``overwrite`` the old bench file is removed before
    the new truth file replaces the old one). If either file exists and ``overwrite`` is
    false, :class:`FileExistsError` is raised before anything is written; a file another
    process creates meanwhile is not replaced either (the files are hard-linked into place)
    and whatever this call had placed is removed again. ``truth=None`` writes the bench file
    only. Returns ``(bench_path, truth_path)``.

    Parameters
    ----------
    bench : BenchData
        The bench channels and metadata.
    truth : TruthData or None
        The simulator's data, or None for a bench file alone.
    path : str or Path
        The bench file ``NAME.npz`` (the truth file goes beside it); a ``.truth.npz`` name
        is refused.
    overwrite : bool, optional
        Replace existing files (default False: refuse).
    compress : bool or None, optional
        Deflate the arrays of both files (True) or of neither (False); default None: the
        bench file stored (:data:`BENCH_COMPRESS`), the truth file deflated
        (:data:`TRUTH_COMPRESS`).

    Returns
    -------
    bench_path : Path
        The bench file written.
    truth_path : Path or None
        The truth file written (None when ``truth`` is None).

    Raises
    ------
    FileExistsError
        A file exists and ``overwrite`` is false (nothing is written).
    vsensor.errors.DataError
        ``bench`` or ``truth`` fails the loader's checks.
    """
    bench_path = _as_npz_path(path)
    if bench_path.name.endswith(_TRUTH_SUFFIX):
        raise VsensorError(f"{bench_path}: give the bench path NAME.npz, not the truth path")
    truth_path = truth_path_for(bench_path) if truth is not None else None
    _check_writable([p for p in (bench_path, truth_path) if p is not None], overwrite)
    b_arrays, b_meta = _validated_bench_content(bench, bench_path)
    pairs = []
    try:
        if truth is not None:
            t_arrays, t_meta = _validated_truth_content(truth, truth_path)
            pairs.append((_write_temp(truth_path, t_arrays, _meta_to_json(t_meta, truth_path),
                                      TRUTH_COMPRESS if compress is None else compress), truth_path))
        pairs.append((_write_temp(bench_path, b_arrays, _meta_to_json(b_meta, bench_path),
                                  BENCH_COMPRESS if compress is None else compress), bench_path))
    except BaseException:
        for tmp, _ in pairs:
            _remove_quietly(tmp)
        raise
    _commit(pairs, overwrite)
    return bench_path, truth_path


# ----------------------------------------------------------------------------- reading
#: Largest decompressed size [bytes] of one array read from a file (1 GiB; a 50-cycle
#: test-cell truth file's largest array is about 20 MB). Checked against the zip member's
#: declared size and the .npy header's shape and dtype *before* anything is inflated.
MAX_ARRAY_BYTES = 1 << 30

#: Largest metadata string [bytes] read (the JSON of a bench file is a few kB).
MAX_META_BYTES = 16 << 20


def _os_problem(e: OSError) -> str:
    """A one-line description of an OS error (no errno number, no repeated file name)."""
    import errno as _errno

    if e.errno == _errno.ELOOP:
        return "symbolic link loop (too many levels of symbolic links)"
    if e.errno == _errno.ENAMETOOLONG:
        return "file name too long"
    if e.errno in (_errno.EACCES, _errno.EPERM):
        return "permission denied"
    if e.errno == _errno.ENOENT:
        return "no such file"
    if e.errno == _errno.ENOTDIR:
        return "a component of the path is not a directory"
    if e.errno == _errno.EISDIR:
        return "is a directory, not a file"
    return (e.strerror or type(e).__name__).strip().lower() if e.strerror else str(e)


class _Archive:
    """An opened .npz archive whose members are read lazily and with bounded size."""

    def __init__(self, path: Path, fh, zf: zipfile.ZipFile):
        self.path = path
        self._fh = fh
        self._zf = zf
        self.members = {}
        self.stats = {}  # key -> {"finite", "increasing"} of a float64 member as it was read
        self.float64_keys = frozenset()  # members converted to float64 as they are read
        for info in zf.infolist():
            if info.filename.endswith(".npy"):
                self.members.setdefault(info.filename[:-4], info)
        self.files = list(self.members)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self):
        try:
            self._zf.close()
        finally:
            self._fh.close()

    def __contains__(self, key):
        return key in self.members

    def __getitem__(self, key):
        return _read_array(self, key, self.path)


class _LazyArrays(dict):
    """The arrays of a file as a mapping whose values are only inflated when looked up:
    keys a validator ignores are never decompressed. Keys of ``float64_keys`` (the
    channels the validator converts to float64) are converted while they are read."""

    def __init__(self, archive: _Archive, keys, float64_keys=(), cache=None):
        super().__init__((k, None) for k in keys)
        self._archive = archive
        archive.float64_keys = frozenset(float64_keys)
        self._cache = dict(cache or {})

    def __getitem__(self, key):
        if not dict.__contains__(self, key):
            raise KeyError(key)
        if key not in self._cache:
            self._cache[key] = _read_array(self._archive, key, self._archive.path)
        return self._cache[key]

    def get(self, key, default=None):
        return self[key] if key in self else default

    @property
    def stats(self) -> dict:
        """What the reader noted of the arrays as they were read (see :func:`_read_stored`)."""
        return self._archive.stats

    def items(self):
        return [(k, self[k]) for k in self.keys()]

    def values(self):
        return [self[k] for k in self.keys()]

    def close(self):
        self._archive.close()


def _open_npz(path: Path) -> _Archive:
    """Open ``path`` as an .npz archive, turning every way it can fail into DataError."""
    import os
    import stat

    try:
        st = os.stat(path)
    except OSError as e:
        raise DataError(path, None, _os_problem(e)) from None
    except ValueError as e:  # embedded NUL byte
        raise DataError(path, None, f"not a valid file name ({e})") from None
    if not stat.S_ISREG(st.st_mode):
        raise DataError(path, None, "is not a regular file")
    size = st.st_size
    if size == 0:
        raise DataError(path, None, "empty file (0 bytes)")
    try:
        fh = open(path, "rb")
    except OSError as e:
        raise DataError(path, None, _os_problem(e)) from None
    try:
        head = fh.read(6)
        fh.seek(0)
        try:
            zf = zipfile.ZipFile(fh)
        except (zipfile.BadZipFile, zipfile.LargeZipFile, EOFError, OSError, ValueError,
                NotImplementedError) as e:
            if head.startswith(b"PK"):
                why = "its zip directory is missing" if isinstance(e, zipfile.BadZipFile) else str(e)
                raise DataError(path, None, f"truncated or corrupt .npz archive ({size} bytes; "
                                            f"{why})") from None
            if head.startswith(b"\x93NUMPY"):
                raise DataError(path, None, "is a single-array .npy file, not an .npz archive") from None
            raise DataError(path, None, "is not an .npz archive (a zip of .npy arrays)") from None
    except BaseException:
        fh.close()
        raise
    return _Archive(path, fh, zf)


def _read_array(npz: _Archive, key: str, path: Path, limit: int | None = None) -> np.ndarray:
    """One member, checked before it is inflated: the zip header's declared size and the
    .npy header's dtype and shape must stay within ``limit`` (default
    :data:`MAX_ARRAY_BYTES`); Python objects (pickles) are refused unread. A stored numeric
    member of ``npz.float64_keys`` is converted while it is read (the values of
    ``astype(np.float64)``; a deflated one is returned as stored)."""
    limit = MAX_ARRAY_BYTES if limit is None else limit
    info = npz.members.get(key)
    if info is None:
        raise DataError(path, key, "missing")
    if info.file_size > limit:
        raise DataError(path, key, f"too large: {info.file_size} bytes decompressed "
                                   f"(limit {limit} bytes); not read")
    if _is_plain_stored(info):
        return _read_stored(npz, info, key, path, limit, float64=key in npz.float64_keys)
    try:
        with npz._zf.open(info) as fp:
            shape, fortran, dtype, count, nbytes = _npy_header(fp, key, path, limit)
            if nbytes > info.file_size:
                raise DataError(path, key, f"cannot be read: truncated or corrupt (header "
                                           f"declares {nbytes} bytes, the member holds "
                                           f"{info.file_size})")
            data = fp.read(nbytes)
            if len(data) != nbytes:
                raise DataError(path, key, f"cannot be read: truncated or corrupt ({len(data)} "
                                           f"of {nbytes} bytes)")
    except DataError:
        raise
    except RecursionError:
        raise DataError(path, key, "cannot be read: corrupt .npy header") from None
    except Exception as e:  # BadZipFile, zlib.error, struct.error, bad header ... from a damaged member
        raise DataError(path, key, f"cannot be read: truncated or corrupt "
                                   f"({type(e).__name__}: {e})") from None
    arr = np.frombuffer(data, dtype=dtype, count=count)
    if fortran:
        return arr.reshape(shape[::-1]).transpose().copy()
    return arr.reshape(shape).copy()


def _npy_header(fp, key: str, path: Path, limit: int):
    """Shape, order, dtype and byte count of the .npy header at ``fp`` (checked: no
    Python objects, at most ``limit`` bytes)."""
    version = np.lib.format.read_magic(fp)
    if version == (1, 0):
        shape, fortran, dtype = np.lib.format.read_array_header_1_0(fp)
    elif version == (2, 0):
        shape, fortran, dtype = np.lib.format.read_array_header_2_0(fp)
    else:
        shape, fortran, dtype = np.lib.format._read_array_header(fp, version)
    if dtype.hasobject:
        raise DataError(path, key, "holds Python objects (pickled data are not read); "
                                   "store a numeric array")
    count = 1
    for n in shape:
        count *= int(n)
    nbytes = count * dtype.itemsize
    if nbytes > limit:
        raise DataError(path, key, f"too large: shape {shape} of {dtype} is {nbytes} "
                                   f"bytes (limit {limit} bytes); not read")
    return shape, fortran, dtype, count, nbytes


#: Local file header of a zip member: signature, then the name and extra-field lengths at
#: bytes 26-29 (the data follow them).
_LOCAL_HEADER = 30


def _stored_layout(npz: _Archive, info: zipfile.ZipInfo, key: str, path: Path, limit: int) -> tuple:
    """Where a stored member's data lie and what they hold, from its local zip header and
    its .npy header (both checked: the sizes must agree with the zip directory's). Returns
    ``(head, names, header, start, shape, fortran, dtype, count, nbytes)``: the raw bytes of
    the local header, of its name and extra fields and of the .npy header, the offset of the
    .npy header, then the array's shape, order, dtype, element and byte counts; the file
    is left positioned at the member's data."""
    fh = npz._fh
    try:
        fh.seek(info.header_offset)
        head = fh.read(_LOCAL_HEADER)
        if len(head) != _LOCAL_HEADER or head[:4] != b"PK\x03\x04":
            raise DataError(path, key, "cannot be read: truncated or corrupt (bad zip member header)")
        n_names = int.from_bytes(head[26:28], "little") + int.from_bytes(head[28:30], "little")
        names = fh.read(n_names)
        if len(names) != n_names:
            raise DataError(path, key, "cannot be read: truncated or corrupt (bad zip member header)")
        start = info.header_offset + _LOCAL_HEADER + n_names
        shape, fortran, dtype, count, nbytes = _npy_header(fh, key, path, limit)
        n_head = fh.tell() - start
        if n_head + nbytes != info.file_size:
            raise DataError(path, key, f"cannot be read: truncated or corrupt (header declares "
                                       f"{nbytes} bytes, the member holds "
                                       f"{info.file_size - n_head})")
        fh.seek(start)
        header = fh.read(n_head)
    except DataError:
        raise
    except RecursionError:
        raise DataError(path, key, "cannot be read: corrupt .npy header") from None
    except Exception as e:  # struct.error, ValueError ... from a damaged member
        raise DataError(path, key, f"cannot be read: truncated or corrupt "
                                   f"({type(e).__name__}: {e})") from None
    return head, names, header, start, shape, fortran, dtype, count, nbytes


def _converts(layout: tuple, float64: bool) -> bool:
    """Whether :func:`_read_stored` converts the member of ``layout`` to float64 as it reads it."""
    shape, fortran, dtype = layout[4], layout[5], layout[6]
    return float64 and dtype.kind in "fiu" and dtype != np.float64 and (len(shape) <= 1 or not fortran)


def _read_stored(npz: _Archive, info: zipfile.ZipInfo, key: str, path: Path, limit: int,
                 float64: bool = False, sha=None, layout: tuple | None = None,
                 out: np.ndarray | None = None) -> np.ndarray:
    """A member stored without compression, read straight into its array: no inflating
    and no intermediate copy of the whole member. Its size is checked against the zip
    directory and the .npy header, and its CRC-32 against the directory's, like a
    deflated member's.

    The data are read :data:`_CHUNK` bytes at a time; while a chunk is in the core's cache
    its CRC is updated, ``sha`` (a :mod:`hashlib` object, given to hash the file's bytes in
    one pass; the local and .npy headers are fed to it too, so that consecutive members
    hash the file in order) is fed, a numeric member is converted to float64 when
    ``float64`` asks for it (the values of ``astype(np.float64)``), and of a 1-D float64
    result whether it is finite (its sum is: no NaN or Inf in it; of values that rise,
    stored as float64 (time stamps, angles), its first and last values are) and whether its
    values increase are noted in ``npz.stats[key]`` (the validator's checks, without
    another pass over the array). ``layout`` is the member's
    :func:`_stored_layout` where it was read before; ``out`` a 1-D array of the result's
    dtype and element count to read into (a part of one buffer for all the members
    :func:`_read_in_file_order` reads: one allocation, not one per channel)."""
    fh = npz._fh
    if layout is None:
        layout = _stored_layout(npz, info, key, path, limit)
    else:
        fh.seek(layout[3] + len(layout[2]))
    head, names, header, start, shape, fortran, dtype, count, nbytes = layout
    try:
        if sha is not None:
            sha.update(head)
            sha.update(names)
            sha.update(header)
        crc = zlib.crc32(header)
        convert = _converts(layout, float64)
        arr = np.empty(count, dtype=np.float64 if convert else dtype) if out is None else out
        stats = len(shape) == 1 and arr.dtype == np.float64
        total, rising = 0.0, True
        isz = dtype.itemsize
        per = max(1, _CHUNK // isz)
        scratch = np.empty(min(per, count) * isz, np.uint8) if convert else None
        raw = None if convert else arr.view(np.uint8)
        got = 0
        for i in range(0, count, per):
            j = min(count, i + per)
            part = scratch[:(j - i) * isz] if convert else raw[i * isz:j * isz]
            n = fh.readinto(part)
            got += n
            if n != part.size:
                break
            crc = zlib.crc32(part, crc)
            if sha is not None:
                sha.update(part)
            if convert:
                np.copyto(arr[i:j], part.view(dtype), casting="unsafe")
            if stats:
                vals = arr[i:j]
                if rising and not convert:  # time stamps and angles are stored as float64
                    rising = bool(np.greater(vals[1:], vals[:-1]).all()) and (i == 0 or vals[0] > arr[i - 1])
                    if not rising:  # the chunks before, not summed while they rose
                        total += float(np.add.reduce(arr[:i]))
                if convert or not rising:
                    total += float(np.add.reduce(vals))
    except DataError:
        raise
    except Exception as e:  # struct.error, ValueError ... from a damaged member
        raise DataError(path, key, f"cannot be read: truncated or corrupt "
                                   f"({type(e).__name__}: {e})") from None
    if got != nbytes:
        raise DataError(path, key, f"cannot be read: truncated or corrupt ({got} of {nbytes} bytes)")
    if crc != info.CRC:
        raise DataError(path, key, "cannot be read: corrupt (its CRC-32 does not match the zip "
                                   "directory's)")
    if stats:
        if rising and not convert:  # strictly increasing: no NaN, an infinity only at an end
            finite = count == 0 or (math.isfinite(arr[0]) and math.isfinite(arr[-1]))
        else:
            finite = math.isfinite(total)
        npz.stats[key] = {"finite": bool(finite), "increasing": rising and not convert}
    if fortran and not convert:
        return arr.reshape(shape[::-1]).transpose().copy()
    return arr.reshape(shape)


#: Bytes of a stored member read at a time (:func:`_read_stored`): small enough to stay in
#: a core's L2 cache while the CRC, the hash and the conversion run over it.
_CHUNK = 1 << 18


def _is_plain_stored(info: zipfile.ZipInfo) -> bool:
    """A member stored without compression or encryption (:func:`_read_stored` reads it)."""
    return info.compress_type == zipfile.ZIP_STORED and not info.flag_bits & 0x1 \
        and info.compress_size == info.file_size


def _hash_span(fh, start: int, end: int | None, sha) -> int:
    """Feed the file's bytes ``start`` … ``end`` (None: to its end) to ``sha``; returns
    the offset reached."""
    fh.seek(start)
    pos = start
    while end is None or pos < end:
        block = fh.read(_CHUNK if end is None else min(_CHUNK, end - pos))
        if not block:
            break
        sha.update(block)
        pos += len(block)
    return pos


def _read_in_file_order(npz: _Archive, keys, float64_keys, path: Path,
                        digest: bool = True) -> tuple[dict, str | None]:
    """The members ``keys`` read (as :func:`_read_array` reads them, those of
    ``float64_keys`` as float64) in one pass over the file that also gives the SHA-256 of
    all its bytes: the members in the order they are stored, the bytes between and after
    them (zip directory) hashed as they are. A member that is not read (another key, a
    deflated one: read later from the archive) is hashed as stored. Where the members
    overlap (no regular archive does) the file is hashed again from its start. Without
    ``digest`` nothing is hashed (the digest returned is None).

    The members' headers are read first; the arrays are then read into one buffer
    (:data:`_ALIGN`-aligned parts of it, one allocation for all channels instead of one
    each: the operating system maps a large buffer in huge pages, without a page fault per
    4 kB of every channel). The arrays are views of that buffer."""
    sha = hashlib.sha256() if digest else None
    fh = npz._fh
    out, pos, regular = {}, 0, digest
    order = sorted(npz._zf.infolist(), key=lambda i: i.header_offset)
    plan, size = {}, 0
    for info in order:
        key = info.filename[:-4] if info.filename.endswith(".npy") else None
        if key in keys and npz.members.get(key) is info and _is_plain_stored(info) \
                and info.file_size <= MAX_ARRAY_BYTES:
            layout = _stored_layout(npz, info, key, path, MAX_ARRAY_BYTES)
            f64 = key in float64_keys
            dt = np.dtype(np.float64) if _converts(layout, f64) else layout[6]
            plan[key] = (layout, f64, size, dt)
            size += -(-layout[7] * dt.itemsize // _ALIGN) * _ALIGN
    arena = np.empty(size + _ALIGN, np.uint8)
    shift = -arena.ctypes.data % _ALIGN  # every part starts on a cache line
    arena = arena[shift:shift + size]
    for info in order:
        if digest and info.header_offset < pos:
            regular = False
        key = info.filename[:-4] if info.filename.endswith(".npy") else None
        if key in plan and npz.members.get(key) is info:
            layout, f64, off, dt = plan.pop(key)
            if regular:
                _hash_span(fh, pos, info.header_offset, sha)
            part = _part(arena, off, layout[7], dt)
            out[key] = _read_stored(npz, info, key, path, MAX_ARRAY_BYTES, float64=f64,
                                    sha=sha if regular else None, layout=layout, out=part)
            pos = max(pos, fh.tell())
        elif regular:
            fh.seek(info.header_offset)
            head = fh.read(_LOCAL_HEADER)
            n_names = int.from_bytes(head[26:28], "little") + int.from_bytes(head[28:30], "little") \
                if len(head) == _LOCAL_HEADER else 0
            end = info.header_offset + _LOCAL_HEADER + n_names + info.compress_size
            pos = _hash_span(fh, pos, end, sha)
    if not digest:
        return out, None
    if regular:
        _hash_span(fh, pos, None, sha)
    else:
        sha = hashlib.sha256()
        _hash_span(fh, 0, None, sha)
    return out, sha.hexdigest()


def _part(arena: np.ndarray, offset: int, count: int, dtype: np.dtype) -> np.ndarray:
    """``count`` elements of ``dtype`` of the byte buffer ``arena`` from ``offset`` on (a view)."""
    return arena[offset:offset + count * dtype.itemsize].view(dtype)


#: Alignment [bytes] of each array in the buffer :func:`_read_in_file_order` reads into
#: (a cache line).
_ALIGN = 64


def _canonical_pressure_keys(keys, path) -> None:
    for k in keys:
        m = _PRESSURE_KEY.match(k)
        if m and k != f"pressure_cyl{int(m.group(1))}":
            raise DataError(path, k, f"not a valid channel name: write the cylinder number "
                                     f"without leading zeros ('pressure_cyl{int(m.group(1))}')")


def _read_all(path: Path, float64_keys=(), digest: bool = False):
    """Open the archive at ``path``; returns (meta, arrays), and with ``digest`` (meta,
    arrays, SHA-256 of the file's bytes as hex). ``arrays`` inflates each array only when
    it is looked up (ignored keys are never decompressed), with bounded size, those of
    ``float64_keys`` converted to float64 as they are read. ``digest`` reads the stored
    members of ``float64_keys`` at once, in the same pass over the file that hashes it
    (:func:`_read_in_file_order`); without it they are read at once too, in file order into
    one buffer, unhashed."""
    npz = _open_npz(path)
    try:
        keys = list(npz.files)
        if not keys:
            raise DataError(path, None, "the archive holds no arrays")
        if "meta" not in keys:
            raise DataError(path, "meta", "missing (every working-point file needs the JSON "
                                          "metadata string under key 'meta')")
        meta = _parse_meta(_read_array(npz, "meta", path, MAX_META_BYTES), path)
        _canonical_pressure_keys(keys, path)
        wanted = [k for k in keys if k != "meta"]
        f64 = [k for k in wanted if k in float64_keys or _PRESSURE_KEY.match(k)] if float64_keys else []
        cache, sha = _read_in_file_order(npz, set(f64), set(f64), path, digest)
    except BaseException:
        npz.close()
        raise
    lazy = _LazyArrays(npz, wanted, f64, cache)
    return (meta, lazy, sha) if digest else (meta, lazy)


def _parse_meta(raw: np.ndarray, path: Path) -> dict:
    if raw.dtype.kind == "U" and raw.size == 1:
        text = str(raw.reshape(()))
    elif raw.dtype.kind == "S" and raw.size == 1:
        text = raw.reshape(()).item().decode("utf-8", errors="replace")
    elif raw.dtype == np.uint8 and raw.ndim == 1:
        text = raw.tobytes().decode("utf-8", errors="replace")
    else:
        raise DataError(path, "meta", f"must be one JSON string, got dtype {raw.dtype} shape {raw.shape}")
    try:
        meta = json.loads(text)
    except json.JSONDecodeError as e:
        raise DataError(path, "meta", f"is not valid JSON ({e})") from None
    except RecursionError:
        raise DataError(path, "meta", "is nested too deeply to be read") from None
    except ValueError as e:  # e.g. an integer literal with too many digits
        raise DataError(path, "meta", f"is not valid JSON ({e})") from None
    if not isinstance(meta, dict):
        raise DataError(path, "meta", f"must be a JSON object, got {type(meta).__name__}")
    _check_version(meta, path)
    return meta


def _parse_estimate_meta(raw: np.ndarray, path: Path) -> dict:
    """The JSON object of an estimate file's ``meta`` (no bench format version)."""
    if raw.dtype.kind not in "US" or raw.size != 1:
        raise DataError(path, "meta", f"must be one JSON string, got dtype {raw.dtype} shape {raw.shape}")
    text = str(raw.reshape(())) if raw.dtype.kind == "U" else \
        raw.reshape(()).item().decode("utf-8", errors="replace")
    try:
        meta = json.loads(text)
    except RecursionError:
        raise DataError(path, "meta", "is nested too deeply to be read") from None
    except ValueError as e:
        raise DataError(path, "meta", f"is not valid JSON ({e})") from None
    if not isinstance(meta, dict):
        raise DataError(path, "meta", f"must be a JSON object, got {type(meta).__name__}")
    return meta


def _check_version(meta: dict, path) -> None:
    if "format_version" not in meta:
        raise DataError(path, "meta", "has no 'format_version' "
                                      f"(this vsensor reads {', '.join(SUPPORTED_VERSIONS)})")
    version = meta["format_version"]
    if str(version) not in SUPPORTED_VERSIONS:
        raise DataError(path, "meta", f"unknown format_version {version!r} "
                                      f"(this vsensor reads {', '.join(SUPPORTED_VERSIONS)})")


def read_meta(path) -> dict:
    """The metadata of a bench or truth file without reading its arrays (version checked).

    Raises :class:`~vsensor.errors.DataError` like the loaders for a missing, empty,
    truncated or foreign file, missing metadata or an unknown format version.

    Parameters
    ----------
    path : str or Path
        The ``.npz`` file.

    Returns
    -------
    dict
        The metadata.
    """
    path = Path(path)
    with _open_npz(path) as npz:
        if "meta" not in npz.files:
            raise DataError(path, "meta", "missing (every working-point file needs the JSON "
                                          "metadata string under key 'meta')")
        return _parse_meta(_read_array(npz, "meta", path, MAX_META_BYTES), path)


def load_bench(path) -> BenchData:
    """Read and validate a bench file ``NAME.npz``; never opens the truth file.

    Parameters
    ----------
    path : str or pathlib.Path
        The bench file (format: book chapter "Data"); a ``.truth.npz`` is refused.

    Returns
    -------
    BenchData
        The validated channels in SI units (s, Pa, N m, °C) and the metadata. The channels
        of an uncompressed file are read into one buffer: each is a writable part of it of
        its own, and the buffer is freed when the last of them is.

    Raises
    ------
    vsensor.errors.DataError
        Naming the file, the channel and the problem, for a missing, empty, truncated or
        foreign file, missing metadata or an unknown format version, a missing channel,
        NaN/Inf, non-increasing or duplicated edge times, inconsistent lengths or a wrong
        number of dimensions.

    Examples
    --------
    >>> from vsensor import load_bench
    >>> from vsensor.testcell.grid import bench_path
    >>> bench = load_bench(bench_path(800, 0.5))
    >>> bench.rpm, bench.n_cycles
    (800.0, 50)
    """
    return _load_bench(path, False)[0]


def load_bench_sha256(path) -> tuple[BenchData, str]:
    """:func:`load_bench`, and the SHA-256 of the file's bytes from the same pass over it.

    The file is read once: its members in the order they are stored, every byte between
    and after them (zip headers and directory) fed to the hash as it is read. The digest is
    ``hashlib.sha256(path.read_bytes()).hexdigest()`` of the bytes the data were taken
    from (an estimate's ``source_sha256``, the provenance ``vsensor score`` checks).

    Parameters
    ----------
    path : str or pathlib.Path
        The bench file (as :func:`load_bench`).

    Returns
    -------
    bench : BenchData
        As :func:`load_bench` returns it.
    sha256 : str
        The file's SHA-256, 64 hexadecimal digits.

    Raises
    ------
    vsensor.errors.DataError
        As :func:`load_bench`.
    """
    return _load_bench(path, True)


def _load_bench(path, digest: bool) -> tuple[BenchData, str | None]:
    path = Path(path)
    if path.name.endswith(_TRUTH_SUFFIX):
        raise DataError(path, None, "is a truth file; load_bench reads the bench file NAME.npz "
                                    "(estimators never read the truth)")
    got = _read_all(path, BENCH_CHANNELS, digest)
    meta, lazy = got[0], got[1]
    try:
        arrays, meta = _validate_bench_content(lazy, meta, path)
        warnings = _plausibility.check_bench(arrays, meta, path)
    finally:
        lazy.close()
    pressure = {int(_PRESSURE_KEY.match(k).group(1)): v for k, v in arrays.items()
                if _PRESSURE_KEY.match(k)}
    return BenchData(
        meta=meta,
        optical_edge_times=arrays["optical_edge_times"],
        optical_first_edge_deg=float(arrays["optical_first_edge_deg"]),
        inductive_edge_times=arrays["inductive_edge_times"],
        cam_pulse_times=arrays["cam_pulse_times"],
        pressure_angle_deg=arrays["pressure_angle_deg"],
        pressure=dict(sorted(pressure.items())),
        intake_pressure=arrays["intake_pressure"],
        exhaust_pressure=arrays["exhaust_pressure"],
        brake_torque=arrays["brake_torque"],
        oil_temp_degC=arrays["oil_temp_degC"],
        coolant_temp_degC=arrays["coolant_temp_degC"],
        path=str(path),
        warnings=tuple(warnings),
    ), (got[2] if digest else None)


def load_truth(path) -> TruthData:
    """Read and validate the truth file of a working point (test cell, metrics and
    ``vsensor score`` only).

    Parameters
    ----------
    path : str or Path
        The bench path ``NAME.npz`` or the truth path ``NAME.truth.npz``.

    Returns
    -------
    TruthData
        The validated true pressures [Pa], node angles [rad] and speeds [rad/s], gas
        torques [N m] and the metadata.
    """
    path = truth_path_for(Path(path))
    meta, lazy = _read_all(path, TRUTH_CHANNELS)
    try:
        arrays, meta = _validate_truth_content(lazy, meta, path)
    finally:
        lazy.close()
    extra = {k[len("extra_"):]: v for k, v in arrays.items() if k.startswith("extra_")}
    return TruthData(
        meta=meta,
        pressure_angle_deg=arrays["pressure_angle_deg"],
        pressures=arrays["pressures"],
        time=arrays["time"],
        node_angle=arrays["node_angle"],
        node_speed=arrays["node_speed"],
        gas_torque=arrays["gas_torque"],
        extra=extra,
        path=str(path),
    )


# ----------------------------------------------------------------------------- validation
def _numeric(arr, key: str, path) -> np.ndarray:
    a = np.asarray(arr)
    if a.dtype.kind == "b":
        raise DataError(path, key, "holds booleans (True/False), not numbers; store a numeric array")
    if a.dtype.kind not in "fiub":
        raise DataError(path, key, f"must be a numeric array, got dtype {a.dtype}")
    return a.astype(np.float64, copy=False)


def _finite(a: np.ndarray, key: str, path, unit: str = "") -> None:
    if a.dtype.kind == "f" and math.isfinite(np.add.reduce(a, axis=None)):
        return  # a finite sum has no NaN or Inf in it (one would make it NaN or infinite)
    bad = ~np.isfinite(a)
    if bad.any():
        idx = np.flatnonzero(bad.ravel())
        first = idx[0]
        kinds = []
        flat = a.ravel()
        if np.isnan(flat[idx]).any():
            kinds.append("NaN")
        if np.isinf(flat[idx]).any():
            kinds.append("Inf")
        raise DataError(path, key, f"contains {' and '.join(kinds)} ({idx.size} value"
                                   f"{'s' if idx.size > 1 else ''}, first at index {first})")


def _noted(arrays, key: str, a: np.ndarray, what: str) -> bool:
    """Whether the reader found ``what`` (``"finite"``: no NaN or Inf, ``"increasing"``:
    strictly increasing) true of the array ``a`` of ``key`` as it read it (``arrays.stats``,
    :func:`_read_stored`); False where it noted nothing (an in-memory bench, a deflated
    member): the check is then made on the array."""
    noted = (getattr(arrays, "stats", None) or {}).get(key)
    return bool(noted and noted[what]) and a.dtype == np.float64 and a.ndim == 1


def _ndim(a: np.ndarray, key: str, path, ndim: int) -> None:
    if a.ndim != ndim:
        what = {0: "a scalar", 1: "a 1-D array", 2: "a 2-D array"}[ndim]
        raise DataError(path, key, f"must be {what}, got shape {a.shape}")


def _strictly_increasing(a: np.ndarray, key: str, path, unit: str) -> None:
    if a.size < 2:
        return
    if np.greater(a[1:], a[:-1]).all():  # the finite values' differences > 0, without their array
        return
    d = np.diff(a)
    eq = np.flatnonzero(d == 0)
    lt = np.flatnonzero(d < 0)
    first_eq = eq[0] if eq.size else None
    first_lt = lt[0] if lt.size else None
    if first_eq is not None and (first_lt is None or first_eq < first_lt):
        i = first_eq + 1
        raise DataError(path, key, f"duplicated value at index {i} ({a[i]:.9g} {unit} equals "
                                   f"the previous one; values must be strictly increasing)")
    i = first_lt + 1
    raise DataError(path, key, f"not monotonic: value decreases at index {i} "
                               f"({a[i - 1]:.9g} -> {a[i]:.9g} {unit}; values must be strictly increasing)")


def _get(meta: dict, dotted: str, path, kind=None):
    cur = meta
    for part in dotted.split("."):
        if not isinstance(cur, dict) or part not in cur:
            raise DataError(path, "meta", f"missing key '{dotted}'")
        cur = cur[part]
    if kind == "number":
        if isinstance(cur, bool) or not isinstance(cur, (int, float)) or not math.isfinite(cur):
            raise DataError(path, "meta", f"'{dotted}' must be a finite number, got {cur!r}")
    elif kind == "int":
        if isinstance(cur, bool) or not isinstance(cur, int) and not (
                isinstance(cur, float) and cur.is_integer()):
            raise DataError(path, "meta", f"'{dotted}' must be an integer, got {cur!r}")
        cur = int(cur)
    elif kind == "dict" and not isinstance(cur, dict):
        raise DataError(path, "meta", f"'{dotted}' must be a JSON object, got {cur!r}")
    return cur


def _validate_bench_meta(meta: dict, path) -> dict:
    _check_version(meta, path)
    engine = _get(meta, "engine", path, "dict")
    try:
        spec = EngineSpec.from_dict(engine)
    except SpecError as e:
        raise DataError(path, "meta", f"'engine' is not a valid engine specification: {e}") from None
    except TypeError as e:
        raise DataError(path, "meta", f"'engine' is not a valid engine specification: {e}") from None
    rpm = _get(meta, "setpoint.rpm", path, "number")
    if rpm <= 0:
        raise DataError(path, "meta", f"'setpoint.rpm' must be > 0, got {rpm!r}")
    load = _get(meta, "setpoint.load", path, "number")
    if load < 0:
        raise DataError(path, "meta", f"'setpoint.load' must be >= 0 (fraction of full load), got {load!r}")
    n_cycles = _get(meta, "n_cycles", path, "int")
    if n_cycles < 1:
        raise DataError(path, "meta", f"'n_cycles' must be >= 1, got {n_cycles!r}")
    _get(meta, "sensors", path, "dict")
    epr = None
    if isinstance(meta["sensors"].get("optical"), dict):
        epr = _get(meta, "sensors.optical.edges_per_rev", path, "int")
        if epr < 1:
            raise DataError(path, "meta", f"'sensors.optical.edges_per_rev' must be >= 1, got {epr!r}")
    return {"spec": spec, "n_cycles": n_cycles, "edges_per_rev": epr}


def _validate_bench_content(arrays: dict, meta: dict, path) -> tuple[dict, dict]:
    """Check channels and metadata of a bench file; returns float64 arrays and meta."""
    info = _validate_bench_meta(meta, path)
    n_cycles = info["n_cycles"]
    out = {}
    for key, (kind, unit, meaning) in BENCH_CHANNELS.items():
        if key not in arrays:
            if key in OPTIONAL_ABSENT:
                out[key] = np.empty(0)
                continue
            if key == "optical_first_edge_deg" and not np.asarray(
                    arrays.get("optical_edge_times", ())).size:
                out[key] = np.zeros(())
                continue
            raise DataError(path, key, f"missing: every bench file needs it ({meaning} "
                                       f"[{unit}]; book chapter 'Data')")
        a = _numeric(arrays[key], key, path)
        _ndim(a, key, path, 0 if kind == "scalar" else 1)
        if not _noted(arrays, key, a, "finite"):
            _finite(a, key, path)
        out[key] = a
    # OPTIONAL_EMPTY channels may hold zero values (a bench without that sensor).
    if out["pressure_angle_deg"].size < 2:
        raise DataError(path, "pressure_angle_deg",
                        f"needs at least 2 samples, got {out['pressure_angle_deg'].size}")
    n_opt, n_ind = out["optical_edge_times"].size, out["inductive_edge_times"].size
    if n_opt == 1 or (n_opt == 0 and n_ind < 3):
        raise DataError(path, "optical_edge_times" if n_opt else "inductive_edge_times",
                        f"no crank wheel: {n_opt} optical and {n_ind} inductive edges (a bench "
                        "needs the optical disk or the inductive wheel)")
    if n_opt and info["edges_per_rev"] is None:
        raise DataError(path, "meta", "missing key 'sensors.optical.edges_per_rev'")
    for key, (kind, unit, _) in BENCH_CHANNELS.items():
        if kind in ("edges", "grid") and not _noted(arrays, key, out[key], "increasing"):
            _strictly_increasing(out[key], key, path, unit)
    # Pressure channels: the cylinders listed in meta, or else every pressure_cyl{N} key.
    found = sorted(int(m.group(1)) for k in arrays if (m := _PRESSURE_KEY.match(k)))
    listed = meta.get("sensors", {}).get("pressure", {}).get("cylinders") \
        if isinstance(meta.get("sensors", {}).get("pressure"), dict) else None
    if listed is None:
        cylinders = found
    else:
        if not isinstance(listed, list) or not all(isinstance(c, int) and not isinstance(c, bool)
                                                   for c in listed):
            raise DataError(path, "meta", f"'sensors.pressure.cylinders' must be a list of "
                                          f"cylinder numbers, got {listed!r}")
        cylinders = sorted(listed)
        for c in cylinders:
            if c not in found:
                raise DataError(path, f"pressure_cyl{c}", "missing (cylinder "
                                f"{c} is listed in meta 'sensors.pressure.cylinders')")
        for c in found:
            if c not in cylinders:
                raise DataError(path, f"pressure_cyl{c}", f"cylinder {c} is not listed in "
                                f"meta 'sensors.pressure.cylinders' {cylinders}")
    n_cyl = info["spec"].n_cyl
    n_grid = out["pressure_angle_deg"].size
    for c in cylinders:
        key = f"pressure_cyl{c}"
        if not 1 <= c <= n_cyl:
            raise DataError(path, key, f"cylinder {c} does not exist on a {n_cyl}-cylinder engine")
        a = _numeric(arrays[key], key, path)
        _ndim(a, key, path, 1)
        if not _noted(arrays, key, a, "finite"):
            _finite(a, key, path)
        out[key] = a
    for key, (kind, unit, _) in list(BENCH_CHANNELS.items()) + [
            (f"pressure_cyl{c}", ("on_grid", "Pa", "")) for c in cylinders]:
        if key in OPTIONAL_EMPTY and out[key].size == 0:
            continue
        if kind == "on_grid" and out[key].size != n_grid:
            raise DataError(path, key, f"inconsistent length: {out[key].size} samples but "
                                       f"'pressure_angle_deg' has {n_grid}")
        if kind == "per_cycle" and out[key].size != n_cycles:
            raise DataError(path, key, f"inconsistent length: {out[key].size} value(s) but "
                                       f"meta 'n_cycles' is {n_cycles} (one value per cycle)")
    # Coverage: the recordings must span the n_cycles engine cycles the metadata claims.
    span_deg = out["pressure_angle_deg"][-1] - out["pressure_angle_deg"][0]
    step_deg = span_deg / (n_grid - 1)
    need_deg = n_cycles * 720.0
    if span_deg + step_deg < need_deg - 1e-6 * need_deg:
        raise DataError(path, "pressure_angle_deg", f"inconsistent length: covers "
                        f"{span_deg + step_deg:.6g} deg but meta 'n_cycles' = {n_cycles} needs "
                        f"{need_deg:.6g} deg")
    if n_opt:
        need_edges = 2 * info["edges_per_rev"] * n_cycles
        if n_opt < need_edges:
            raise DataError(path, "optical_edge_times", f"inconsistent length: {n_opt} edges but "
                            f"meta 'n_cycles' = {n_cycles} at {info['edges_per_rev']} edges/rev needs "
                            f"at least {need_edges}")
    if n_ind:
        teeth, missing = (_get(meta, f"sensors.inductive.{k}", path, "int") for k in ("teeth", "missing"))
        _get(meta, "sensors.inductive.gap_end_deg", path, "number")
        if "first_edge_deg" in meta["sensors"]["inductive"]:
            _get(meta, "sensors.inductive.first_edge_deg", path, "number")
        epr_ind = teeth - missing
        need = 2 * epr_ind * n_cycles - epr_ind
        if not n_opt and n_ind < need:
            raise DataError(path, "inductive_edge_times", f"inconsistent length: {n_ind} edges but "
                            f"meta 'n_cycles' = {n_cycles} at {epr_ind} edges/rev needs about "
                            f"{2 * epr_ind * n_cycles}")
    if out["cam_pulse_times"].size:
        _get(meta, "sensors.cam.pulse_deg", path, "number")
    out["optical_first_edge_deg"] = out["optical_first_edge_deg"].reshape(())
    return out, meta


def _validated_bench_content(bench: BenchData, path) -> tuple[dict, dict]:
    if not isinstance(bench, BenchData):
        raise VsensorError(f"expected BenchData, got {type(bench).__name__}")
    meta = _json_roundtrip(bench.meta)
    arrays = _bench_arrays(bench)
    _validate_bench_content(arrays, meta, path)
    return arrays, meta


def validate_bench(bench: BenchData, path=None) -> BenchData:
    """Apply the loader's checks to an in-memory :class:`BenchData`; returns it unchanged.

    Parameters
    ----------
    bench : BenchData
        The data.
    path : str or Path, optional
        Names the data in errors (default ``bench.path`` or ``"<memory>"``).

    Returns
    -------
    BenchData
        ``bench`` itself.
    """
    _validated_bench_content(bench, path or bench.path or "<memory>")
    return bench


def _validate_truth_content(arrays: dict, meta: dict, path) -> tuple[dict, dict]:
    _check_version(meta, path)
    out = {}
    for key, (ndim, unit, _) in TRUTH_CHANNELS.items():
        if key not in arrays:
            raise DataError(path, key, f"missing (a truth file needs {', '.join(TRUTH_CHANNELS)})")
        a = _numeric(arrays[key], key, path)
        _ndim(a, key, path, ndim)
        _finite(a, key, path)
        out[key] = a
    _strictly_increasing(out["pressure_angle_deg"], "pressure_angle_deg", path, "deg")
    _strictly_increasing(out["time"], "time", path, "s")
    n_grid = out["pressure_angle_deg"].size
    n_t = out["time"].size
    for key in ("pressures", "gas_torque"):
        if out[key].shape[1] != n_grid:
            raise DataError(path, key, f"inconsistent length: {out[key].shape[1]} samples per "
                                       f"cylinder but 'pressure_angle_deg' has {n_grid}")
    if out["gas_torque"].shape[0] != out["pressures"].shape[0]:
        raise DataError(path, "gas_torque", f"inconsistent shape: {out['gas_torque'].shape[0]} "
                        f"cylinders but 'pressures' has {out['pressures'].shape[0]}")
    for key in ("node_angle", "node_speed"):
        if out[key].shape[1] != n_t:
            raise DataError(path, key, f"inconsistent length: {out[key].shape[1]} samples per "
                                       f"node but 'time' has {n_t}")
    if out["node_angle"].shape[0] != out["node_speed"].shape[0]:
        raise DataError(path, "node_speed", f"inconsistent shape: {out['node_speed'].shape[0]} "
                        f"nodes but 'node_angle' has {out['node_angle'].shape[0]}")
    for key, a in arrays.items():
        if key.startswith("extra_"):
            a = np.asarray(a)
            if a.dtype.kind not in "fiub":
                raise DataError(path, key, f"must be a numeric array, got dtype {a.dtype}")
            out[key] = a
    return out, meta


def _validated_truth_content(truth: TruthData, path) -> tuple[dict, dict]:
    if not isinstance(truth, TruthData):
        raise VsensorError(f"expected TruthData, got {type(truth).__name__}")
    meta = _json_roundtrip(truth.meta)
    arrays = _truth_arrays(truth)
    _validate_truth_content(arrays, meta, path)
    return arrays, meta


def validate_truth(truth: TruthData, path=None) -> TruthData:
    """Apply the truth loader's checks to an in-memory :class:`TruthData`; returns it.

    Parameters
    ----------
    truth : TruthData
        The data.
    path : str or Path, optional
        Names the data in errors (default ``truth.path`` or ``"<memory>"``).

    Returns
    -------
    TruthData
        ``truth`` itself.

    Raises
    ------
    vsensor.errors.DataError
        The first problem the loader would report for such a file.
    """
    _validated_truth_content(truth, path or truth.path or "<memory>")
    return truth


# ----------------------------------------------------------------------------- summary
def summary(bench: BenchData) -> str:
    """One-line description of a bench file: setpoint, cycles, channels, duration.

    Parameters
    ----------
    bench : BenchData
        The data.

    Returns
    -------
    str
        Setpoint, cycles, duration [s], edge and pulse counts, pressure cylinders and
        grid step [deg], format version and the channels not recorded, e.g.
        ``"wp_0800rpm_050pct.npz: 800 rpm, load 50 %, 50 cycles, ..."``.
    """
    name = Path(bench.path).name if bench.path else "<memory>"
    t = bench.optical_edge_times if len(bench.optical_edge_times) else bench.inductive_edge_times
    duration = float(t[-1] - t[0]) if t.size > 1 else 0.0
    t = bench.optical_edge_times
    grid = np.asarray(bench.pressure_angle_deg)
    step = float(np.median(np.diff(grid))) if grid.size > 1 else float("nan")
    cyls = ",".join(str(c) for c in sorted(bench.pressure)) or "none"
    missing = missing_channels(bench)
    return (
        f"{name}: {bench.rpm:g} rpm, load {bench.load * 100:g} %, {bench.n_cycles} "
        f"cycle{'s' if bench.n_cycles != 1 else ''}, "
        f"{duration:.3f} s; optical {t.size} edges, inductive {bench.inductive_edge_times.size} "
        f"edges, cam {bench.cam_pulse_times.size} pulses, pressure cyl {cyls} "
        f"({grid.size} samples at {step:.3g} deg), format {bench.meta.get('format_version')}"
        + (f"; not recorded: {', '.join(missing)}" if missing else "")
    )


def missing_channels(bench: BenchData) -> list:
    """The optional channels (:data:`OPTIONAL_EMPTY`) this bench does not have (empty).

    Parameters
    ----------
    bench : BenchData
        The data.

    Returns
    -------
    list of str
        Channel names.
    """
    return [k for k in OPTIONAL_EMPTY if np.asarray(getattr(bench, k)).size == 0]

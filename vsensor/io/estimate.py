"""The estimate file: what ``vsensor estimate`` writes and ``vsensor score`` reads (format in
the book, "The estimate file").

An estimate file is an ``.npz`` with the crank-angle grid ``theta_deg`` [deg], each
estimated cylinder's pressure ``pressure_pa_cyl{n}`` [Pa], its 1-σ ``sigma_pa_cyl{n}`` [Pa],
validity mask ``valid_cyl{n}`` and, from the thesis chain, the separated gas torque
``t_gas_nm_cyl{n}`` [N m]; optional per-cycle arrays ``percycle_*``; and ``meta``, a JSON
string with the format and version, the estimator that made it (``method``, a name of the
registry :mod:`vsensor.estimators.registry`), the per-cylinder summary and the units of every
key (``UNITS``). :func:`save_estimate` writes it atomically; :func:`load_estimate` reads
formats 1.0 and 2.0, validating every key, and a file written without ``method`` reads with
``meta["method"] = None``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vsensor.errors import DataError, VsensorError
from vsensor.io.atomic import _check_writable, _commit, _meta_to_json, _write_temp
from vsensor.io.bench import _open_npz, _parse_estimate_meta, _read_array

__all__ = [
    "save_estimate",
    "load_estimate",
]


#: Identifies an estimate file (key ``meta["format"]``) and its version.
ESTIMATE_FORMAT = "vsensor-estimate"

#: Version written. 2.0 names the unit in every key that has one (book, "Units in key
#: names"): ``pressure_pa_cyl{n}``, ``sigma_pa_cyl{n}``, ``t_gas_nm_cyl{n}``,
#: ``percycle_work_j``, ``setpoint.speed_rpm`` / ``setpoint.load_frac``.
ESTIMATE_VERSION = "2.0"

#: Versions :func:`load_estimate` reads (1.0 is renamed to the 2.0 keys on reading).
READABLE_VERSIONS = ("1.0", "2.0")

#: Array keys of format 1.0 → 2.0 (``{c}`` the cylinder number).
_V1_ARRAYS = {"pressure_cyl{c}": "pressure_pa_cyl{c}", "sigma_cyl{c}": "sigma_pa_cyl{c}",
              "t_gas_cyl{c}": "t_gas_nm_cyl{c}"}
_V1_PERCYCLE = {"percycle_work_J": "percycle_work_j"}

#: Units of the keys of an estimate file (written as ``meta["units"]``).
UNITS = {"theta_deg": "deg", "pressure_pa_cyl{n}": "Pa", "sigma_pa_cyl{n}": "Pa", "valid_cyl{n}": "bool",
         "t_gas_nm_cyl{n}": "N m", "imep_pa": "Pa", "imep_net_pa": "Pa", "imep_gross_pa": "Pa",
         "p_max_pa": "Pa", "theta_max_deg": "deg after the cylinder's firing TDC",
         "ca10_deg": "deg after firing TDC", "ca50_deg": "deg after firing TDC",
         "ca90_deg": "deg after firing TDC", "burn_duration_deg": "deg", "q_apparent_j": "J",
         "soc_deg": "deg after firing TDC", "duration_deg": "deg", "shape": "-", "energy_kj": "kJ",
         "speed_rpm": "rev/min", "load_frac": "fraction of full-load torque (0..1)",
         "percycle_imep_pa": "Pa", "percycle_sigma_pa": "Pa", "percycle_work_j": "J"}


def _json_safe(obj):
    """A JSON-ready copy: numpy scalars to Python, NaN/inf to None, tuples to lists."""
    if isinstance(obj, dict):
        return {str(k): _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj


def save_estimate(path, result, meta: dict, overwrite: bool = False, extra_arrays: dict | None = None):
    """Write an estimate atomically as an estimate ``.npz`` (module docstring; book,
    "The estimate file").

    Parameters
    ----------
    path : str or pathlib.Path
        The file to write.
    result : vsensor.estimators.registry.BenchEstimate
        :func:`vsensor.pipeline.bench.estimate_bench`'s result (grid [deg], pressures and
        1-σ [Pa], masks, separated torques [N m], summary, calibration record, ``method``).
    meta : dict
        Further JSON-ready metadata (source, wheel, setpoint, warnings …); a ``method`` in it
        must agree with ``result.method``.
    overwrite : bool
        Replace an existing file (else it is refused).
    extra_arrays : dict, optional
        Further named arrays (the per-cycle ``percycle_*`` keys of ``vsensor estimate
        --per-cycle``).

    Returns
    -------
    pathlib.Path
        The path written.
    """
    method = getattr(result, "method", None)
    if method is not None and meta.get("method") not in (None, method):
        raise VsensorError(f"estimate of method {method!r} described as method {meta['method']!r}; nothing written")
    path = Path(path)
    arrays = {"theta_deg": np.asarray(result.grid_deg, float)}
    for c, e in result.estimates.items():
        arrays[f"pressure_pa_cyl{c}"] = np.asarray(e.pressure, float)
        arrays[f"sigma_pa_cyl{c}"] = np.asarray(e.sigma, float)
        arrays[f"valid_cyl{c}"] = np.asarray(e.valid, bool)
        if c in getattr(result, "separations", {}):
            arrays[f"t_gas_nm_cyl{c}"] = np.asarray(result.separations[c].t_gas, float)
    arrays.update({_V1_PERCYCLE.get(k, k): np.asarray(v) for k, v in (extra_arrays or {}).items()})
    no_value = {}
    for k, v in arrays.items():
        if v.dtype == bool:
            continue
        if PER_CYCLE_OPTIONAL.get(k) == "n":  # NaN documented as "no value" (a misfire's CA50)
            if np.any(np.isinf(v)):
                raise VsensorError(f"estimate array {k} holds an infinite value; nothing written")
            n_nan = int(np.count_nonzero(np.isnan(v)))
            if n_nan:
                no_value[k] = n_nan
        elif not np.all(np.isfinite(v)):
            raise VsensorError(f"estimate array {k} is not finite; nothing written")
    full = {"format": ESTIMATE_FORMAT, "format_version": ESTIMATE_VERSION,
            "cylinders": sorted(int(c) for c in result.estimates),
            "summary": _json_safe({str(c): s for c, s in result.summary.items()}),
            "units": dict(UNITS)}
    if getattr(result, "calibration", None):
        full["calibration"] = _json_safe(result.calibration)
    full.update(_json_safe(_per_cycle_meta_v2(_setpoint_v2(meta))))
    if no_value:  # quality flag: how many firings have no value, per array
        n_all = int(np.asarray(arrays.get("percycle_cylinder", [])).size)
        full.setdefault("quality", []).append(
            {"flag": "per_cycle_no_value", "counts": dict(sorted(no_value.items())),
             "detail": "NaN where a firing has no value (e.g. no CA50 of a misfire or a late burn): "
                       + ", ".join(f"{k} {n} of {n_all}" for k, n in sorted(no_value.items()))})
    if method is not None:
        full["method"] = method
    _check_writable([path], overwrite)
    tmp = _write_temp(path, arrays, _meta_to_json(full, path), compress=True)
    _commit([(tmp, path)], overwrite)
    return path


def load_estimate(path) -> dict:
    """Read an estimate file (formats ``READABLE_VERSIONS``; 1.0 renamed to the 2.0 keys).

    Parameters
    ----------
    path : str or pathlib.Path
        The estimate file.

    Returns
    -------
    dict
        Its arrays by key (pressures [Pa], grid [deg] …, ``UNITS``), ``meta`` (dict;
        ``meta["method"]`` the estimator's name, None for a file written without one) and
        ``cylinders`` (list of int). Any unreadable, foreign or malformed file raises
        :class:`~vsensor.errors.DataError` naming file and key (sizes bounded as for bench
        files).
    """
    path = Path(path)
    with _open_npz(path) as npz:
        if "meta" not in npz.files:
            raise DataError(path, "meta", "missing: not a vsensor estimate file")
        meta = _parse_estimate_meta(_read_array(npz, "meta", path, 16 << 20), path)
        if meta.get("format") != ESTIMATE_FORMAT:
            raise DataError(path, "meta", f"format is {meta.get('format')!r}, expected {ESTIMATE_FORMAT!r}")
        version = meta.get("format_version")
        if version not in READABLE_VERSIONS:
            raise DataError(path, "meta", f"format_version {version!r} is not one this vsensor reads "
                                          f"({', '.join(READABLE_VERSIONS)})")
        v1 = version == "1.0"
        key_of = (lambda new: _v1_key(new)) if v1 else (lambda new: new)
        raw = meta.get("cylinders", [])
        if not isinstance(raw, list) or not all(isinstance(c, int) and not isinstance(c, bool)
                                                and 1 <= c <= 64 for c in raw):
            raise DataError(path, "meta", f"'cylinders' must be a list of cylinder numbers, got {raw!r}")
        cyls = sorted(set(raw))
        if not isinstance(meta.get("summary", {}), dict):
            raise DataError(path, "meta", "'summary' must be a JSON object")
        if "theta_deg" not in npz.files:
            raise DataError(path, "theta_deg", "missing")
        data = {"theta_deg": _read_array(npz, "theta_deg", path)}
        _estimate_array(data["theta_deg"], "theta_deg", path, "f")
        if data["theta_deg"].ndim != 1 or data["theta_deg"].size < 2:
            raise DataError(path, "theta_deg", f"must be a 1-D grid of at least 2 angles, got shape "
                                               f"{data['theta_deg'].shape}")
        if not np.all(np.isfinite(data["theta_deg"])) or np.any(np.diff(data["theta_deg"]) <= 0):
            raise DataError(path, "theta_deg", "must be finite and strictly increasing")
        th = data["theta_deg"]
        if th[0] < 0.0 or th[-1] >= 720.0 or th.size > 720 * 100:
            raise DataError(path, "theta_deg", f"must be a grid inside one engine cycle 0 .. 720 deg "
                                               f"(at most {720 * 100} samples), got {th[0]:.6g} .. "
                                               f"{th[-1]:.6g} deg, {th.size} samples")
        for c in cyls:
            for new, kind in ((f"pressure_pa_cyl{c}", "f"), (f"sigma_pa_cyl{c}", "f"), (f"valid_cyl{c}", "b"),
                              (f"t_gas_nm_cyl{c}", "f")):
                key = key_of(new)
                if key not in npz.files:
                    if key.startswith("t_gas"):
                        continue
                    raise DataError(path, key, "missing")
                a = _read_array(npz, key, path)
                _estimate_array(a, key, path, kind)
                if a.shape != data["theta_deg"].shape:
                    raise DataError(path, key, f"has {a.shape} samples, theta_deg {data['theta_deg'].shape}")
                data[new] = a
        data.update(_per_cycle_arrays(npz, path, v1))
    if v1:
        meta = _per_cycle_meta_v2(_setpoint_v2(meta))
        meta["units"] = dict(UNITS)
        meta["read_from_format_version"] = "1.0"
    meta.setdefault("method", None)
    if meta["method"] is not None and not isinstance(meta["method"], str):
        raise DataError(path, "meta", f"'method' must be a name, got {meta['method']!r}")
    data["meta"] = meta
    data["cylinders"] = cyls
    return data


#: The per-cycle keys of ``vsensor estimate --per-cycle`` and their kinds (i integer, f float,
#: b bool, n float with NaN for "no value", e.g. the CA50 of a misfire). These come together:
PER_CYCLE_KEYS = {"percycle_cylinder": "i", "percycle_cycle": "i", "percycle_imep_pa": "f",
                  "percycle_sigma_pa": "f", "percycle_misfire": "b"}
#: … and these are optional: the segment-work path's work, the combustion path's metrics.
PER_CYCLE_OPTIONAL = {"percycle_work_j": "f", "percycle_ca50_deg": "n", "percycle_sigma_ca50_deg": "n",
                      "percycle_p_max_pa": "n", "percycle_sigma_p_max_pa": "n", "percycle_theta_max_deg": "n",
                      "percycle_sigma_theta_max_deg": "n"}


def _per_cycle_arrays(npz, path, v1: bool) -> dict:
    """The per-cycle arrays of an estimate file (all or none; 1-D, one entry per firing)."""
    old = {v: k for k, v in _V1_PERCYCLE.items()}
    names = {k: (old.get(k, k) if v1 else k) for k in {**PER_CYCLE_KEYS, **PER_CYCLE_OPTIONAL}}
    present = [k for k, n in names.items() if n in npz.files]
    if not present:
        return {}
    missing = [names[k] for k in PER_CYCLE_KEYS if k not in present]
    if missing:
        raise DataError(path, missing[0], "missing (the per-cycle keys come together)")
    out, n = {}, None
    optional = {k: v for k, v in PER_CYCLE_OPTIONAL.items() if names.get(k, k) in npz.files}
    for key, kind in {**PER_CYCLE_KEYS, **optional}.items():
        name = names.get(key, key)
        a = _read_array(npz, name, path)
        if a.ndim != 1:
            raise DataError(path, name, f"must be 1-D (one entry per firing), got shape {a.shape}")
        if (kind == "b" and a.dtype.kind != "b") or (kind == "i" and a.dtype.kind not in "iu") \
                or (kind in "fn" and a.dtype.kind not in "fiu"):
            raise DataError(path, name, f"has dtype {a.dtype}, expected "
                                        f"{ {'b': 'bool', 'i': 'integer', 'f': 'numeric', 'n': 'numeric'}[kind]}")
        if kind == "f" and not np.all(np.isfinite(a)):
            raise DataError(path, name, "contains NaN or Inf")
        if kind == "n" and np.any(np.isinf(a)):
            raise DataError(path, name, "contains Inf")
        if n is not None and a.size != n:
            raise DataError(path, name, f"has {a.size} entries, percycle_cylinder {n}")
        n = a.size
        out[key] = a
    return out


def _v1_key(new: str) -> str:
    """The format-1.0 name of a 2.0 array key."""
    for old, cur in _V1_ARRAYS.items():
        prefix = cur.split("{")[0]
        if new.startswith(prefix):
            return old.split("{")[0] + new[len(prefix):]
    return new


def _per_cycle_meta_v2(meta: dict) -> dict:
    """``meta`` with ``per_cycle.calibration.mean_work_J`` written ``mean_work_j`` (the
    lower-case unit suffix of format 2.0)."""
    cal = (meta.get("per_cycle") or {}).get("calibration") if isinstance(meta.get("per_cycle"), dict) else None
    if not isinstance(cal, dict) or "mean_work_J" not in cal:
        return meta
    cal = {("mean_work_j" if k == "mean_work_J" else k): v for k, v in cal.items()}
    return {**meta, "per_cycle": {**meta["per_cycle"], "calibration": cal}}


def _setpoint_v2(meta: dict) -> dict:
    """``meta`` with ``setpoint`` keyed ``speed_rpm`` / ``load_frac`` (the bench file's
    ``rpm`` / ``load`` renamed); other keys unchanged."""
    sp = meta.get("setpoint")
    if not isinstance(sp, dict) or not ({"rpm", "load"} & set(sp)):
        return meta
    ren = {"rpm": "speed_rpm", "load": "load_frac"}
    return {**meta, "setpoint": {ren.get(k, k): v for k, v in sp.items()}}


def _estimate_array(a, key, path, kind):
    if kind == "b":
        if a.dtype.kind != "b":
            raise DataError(path, key, f"must be a boolean mask, got dtype {a.dtype}")
        return
    if a.dtype.kind not in "fi":
        raise DataError(path, key, f"must be a numeric array, got dtype {a.dtype}")
    if not key.startswith("theta") and not np.all(np.isfinite(a)):
        raise DataError(path, key, "contains NaN or Inf")

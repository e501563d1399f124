"""vsensor.io.estimate."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vsensor.errors import DataError, VsensorError
from vsensor.io.atomic import _check_writable, _commit, _meta_to_json, _write_temp

__all__ = [
    "save_estimate",
    "load_estimate",
]


#: Identifies an estimate file (key ``meta["format"]``) and its version.
ESTIMATE_FORMAT = "vsensor-estimate"


ESTIMATE_VERSION = "1.0"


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


def save_estimate(path, result: dict, meta: dict, overwrite: bool = False, extra_arrays: dict | None = None):
    """Write :func:`vsensor.pipeline.bench.estimate_bench`'s result atomically as an estimate ``.npz`` (format in
    the book, chapter 5, "The estimate file format"). Refuses an existing file unless
    ``overwrite``. ``extra_arrays`` adds further named arrays (the per-cycle ``percycle_*``
    keys of ``vsensor estimate --per-cycle``). Returns the path."""

    path = Path(path)
    arrays = {"theta_deg": np.asarray(result.grid_deg, float)}
    for c, e in result.estimates.items():
        arrays[f"pressure_cyl{c}"] = np.asarray(e.pressure, float)
        arrays[f"sigma_cyl{c}"] = np.asarray(e.sigma, float)
        arrays[f"valid_cyl{c}"] = np.asarray(e.valid, bool)
        if c in getattr(result, "separations", {}):
            arrays[f"t_gas_cyl{c}"] = np.asarray(result.separations[c].t_gas, float)
    arrays.update({k: np.asarray(v) for k, v in (extra_arrays or {}).items()})
    for k, v in arrays.items():
        if v.dtype != bool and not np.all(np.isfinite(v)):
            raise VsensorError(f"estimate array {k} is not finite; nothing written")
    full = {"format": ESTIMATE_FORMAT, "format_version": ESTIMATE_VERSION,
            "cylinders": sorted(int(c) for c in result.estimates),
            "summary": _json_safe({str(c): s for c, s in result.summary.items()}),
            "units": {"theta_deg": "deg", "pressure": "Pa", "sigma": "Pa", "t_gas": "N m", "imep_pa": "Pa",
                      "imep_net_pa": "Pa", "imep_gross_pa": "Pa", "p_max_pa": "Pa",
                      "theta_max_deg": "deg after the cylinder's firing TDC",
                      "ca10_deg": "deg after firing TDC", "ca50_deg": "deg after firing TDC",
                      "ca90_deg": "deg after firing TDC", "burn_duration_deg": "deg", "q_apparent_j": "J",
                      "wiebe": "soc_deg, duration_deg [deg], shape [-], energy_kj [kJ]"}}
    if getattr(result, "calibration", None):
        full["calibration"] = _json_safe(result.calibration)
    full.update(_json_safe(meta))
    _check_writable([path], overwrite)
    tmp = _write_temp(path, arrays, _meta_to_json(full, path), compress=True)
    _commit([(tmp, path)], overwrite)
    return path


def load_estimate(path) -> dict:
    """Read an estimate file: a dict of its arrays plus ``meta`` (dict) and ``cylinders``
    (list of int). Raises :class:`~vsensor.errors.DataError` naming file and key for any
    unreadable, foreign or malformed file (sizes bounded as for bench files)."""
    from vsensor.io.bench import _open_npz, _parse_estimate_meta, _read_array

    path = Path(path)
    with _open_npz(path) as npz:
        if "meta" not in npz.files:
            raise DataError(path, "meta", "missing: not a vsensor estimate file")
        meta = _parse_estimate_meta(_read_array(npz, "meta", path, 16 << 20), path)
        if meta.get("format") != ESTIMATE_FORMAT:
            raise DataError(path, "meta", f"format is {meta.get('format')!r}, expected {ESTIMATE_FORMAT!r}")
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
            for key, kind in ((f"pressure_cyl{c}", "f"), (f"sigma_cyl{c}", "f"), (f"valid_cyl{c}", "b"),
                              (f"t_gas_cyl{c}", "f")):
                if key not in npz.files:
                    if key.startswith("t_gas"):
                        continue
                    raise DataError(path, key, "missing")
                a = _read_array(npz, key, path)
                _estimate_array(a, key, path, kind)
                if a.shape != data["theta_deg"].shape:
                    raise DataError(path, key, f"has {a.shape} samples, theta_deg {data['theta_deg'].shape}")
                data[key] = a
        _read_per_cycle(npz, path, data)
    data["meta"] = meta
    data["cylinders"] = cyls
    return data


#: Per-cycle arrays of ``vsensor estimate --per-cycle`` (issue 12) and their kinds:
#: ``i`` integer, ``b`` boolean, ``f`` finite float, ``n`` float with NaN for "no value".
PER_CYCLE_ARRAYS = {"percycle_cylinder": "i", "percycle_cycle": "i", "percycle_imep_pa": "f",
                    "percycle_sigma_pa": "f", "percycle_misfire": "b", "percycle_work_J": "f",
                    "percycle_ca50_deg": "n", "percycle_sigma_ca50_deg": "n", "percycle_p_max_pa": "n",
                    "percycle_sigma_p_max_pa": "n", "percycle_theta_max_deg": "n",
                    "percycle_sigma_theta_max_deg": "n"}


def _read_per_cycle(npz, path, data) -> None:
    """The per-cycle arrays present in an estimate file, checked: 1-D, one entry per firing
    (the length of ``percycle_cylinder``), of their kind."""
    from vsensor.io.bench import _read_array

    keys = [k for k in PER_CYCLE_ARRAYS if k in npz.files]
    if not keys:
        return
    if "percycle_cylinder" not in keys or "percycle_cycle" not in keys:
        raise DataError(path, "percycle_cylinder", "per-cycle arrays need percycle_cylinder and percycle_cycle")
    n = None
    for key in keys:
        a = _read_array(npz, key, path)
        kind = PER_CYCLE_ARRAYS[key]
        if a.ndim != 1:
            raise DataError(path, key, f"must be 1-D (one entry per firing), got shape {a.shape}")
        n = a.size if n is None else n
        if a.size != n:
            raise DataError(path, key, f"has {a.size} entries, percycle_cylinder has {n}")
        if kind == "i" and a.dtype.kind not in "iu":
            raise DataError(path, key, f"must be an integer array, got dtype {a.dtype}")
        if kind == "b" and a.dtype.kind != "b":
            raise DataError(path, key, f"must be a boolean mask, got dtype {a.dtype}")
        if kind in "fn":
            if a.dtype.kind not in "fi":
                raise DataError(path, key, f"must be a numeric array, got dtype {a.dtype}")
            if (np.any(np.isinf(a)) if kind == "n" else not np.all(np.isfinite(a))):
                raise DataError(path, key, "contains Inf" if kind == "n" else "contains NaN or Inf")
        data[key] = a


def _estimate_array(a, key, path, kind):
    if kind == "b":
        if a.dtype.kind != "b":
            raise DataError(path, key, f"must be a boolean mask, got dtype {a.dtype}")
        return
    if a.dtype.kind not in "fi":
        raise DataError(path, key, f"must be a numeric array, got dtype {a.dtype}")
    if not key.startswith("theta") and not np.all(np.isfinite(a)):
        raise DataError(path, key, "contains NaN or Inf")

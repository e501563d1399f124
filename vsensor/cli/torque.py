"""``vsensor torque FILE``: T_CAD against the rigid-body and the dynamic crankshaft model at
one working point (thesis §5.1–5.2): the per-cylinder mean absolute error over TDC …
TDC+120° (Tables 5.1–5.3, 5.5–5.7) and the frequency of the error's oscillation
(Table 5.4). Reads the bench file only. Thin: parse, call the package, print.
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

from vsensor.calibration.wheel import calibrate_inductive
from vsensor.errors import VsensorError
from vsensor.io.bench import load_bench
from vsensor.io.plausibility import require_processable
from vsensor.pipeline.torque import compare_torques

__all__ = [
    "torque_report",
    "json_safe",
    "register",
]


def json_safe(obj, reasons: dict, where: str = "", reason: str = "not a number"):
    """A JSON-safe copy of ``obj``: every NaN/inf becomes ``null`` and ``reasons[key]``
    (dotted key path) says why (``reason``)."""
    if isinstance(obj, dict):
        return {str(k): json_safe(v, reasons, f"{where}.{k}" if where else str(k), reason)
                for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v, reasons, f"{where}[{i}]", reason) for i, v in enumerate(obj)]
    if isinstance(obj, (float, np.floating)):
        if not math.isfinite(float(obj)):
            reasons[where] = reason
            return None
        return float(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


_NULL_REASONS = {
    "oscillation_frequency_rbm_hz": "no oscillation of the error found (too few extrema on the decreasing "
                                    "parts of T_CAD)",
    "oscillation_frequency_dcm_hz": "no oscillation of the error found, or the dynamic model was not run",
    "mean_abs_error_rbm_nm": "no sample of the cylinder's window TDC..TDC+120 deg in the kept cycles",
    "mean_abs_error_dcm_nm": "no sample of the cylinder's window in the kept cycles, or the dynamic model "
                             "was not run",
}


def torque_report(path, wheel: str | None = None, cutoff_order: float = 15.0,
                  calibrate_pitch: bool = False, reference_cylinder: int | None = None) -> dict:
    """The ``--json`` report of one bench file (see :meth:`vsensor.pipeline.torque.TorqueComparison.to_dict`).
    ``wheel`` defaults to the optical disk if recorded, else the inductive wheel;
    ``reference_cylinder`` to 6 if measured, else the lowest measured cylinder (no
    transducer: model pressures). ``calibrate_pitch``: with the inductive wheel, learn its
    tooth angles against the same file's optical disk first
    (:func:`vsensor.calibration.wheel.calibrate_inductive`). Valid JSON: a value that is
    not a number is ``null`` and ``null_reasons`` says why."""

    if isinstance(cutoff_order, bool) or not (math.isfinite(float(cutoff_order)) and cutoff_order > 0):
        raise VsensorError(f"--cutoff-order must be a positive number of engine orders, got {cutoff_order!r}")
    bench = load_bench(path)
    if reference_cylinder is not None and reference_cylinder not in bench.pressure:
        raise VsensorError(f"--reference-cylinder {reference_cylinder}: {path} has cylinder pressures "
                           f"{sorted(bench.pressure) or 'none'}")
    require_processable(bench, wheel)
    if calibrate_pitch and wheel == "inductive":
        wheel = calibrate_inductive(bench)
    out = {"file": str(path)}
    out.update(compare_torques(bench, wheel=wheel, cutoff_order=cutoff_order,
                               reference_cylinder=reference_cylinder).to_dict())
    reasons = {}
    clean = {}
    for k, v in out.items():
        clean[k] = json_safe(v, reasons, k, _NULL_REASONS.get(k, "not a number"))
    clean["null_reasons"] = reasons
    return clean


def _num(v, fmt):
    return "n/a" if v is None else format(v, fmt)


def _handler(args) -> int:
    rep = torque_report(args.file, wheel=args.wheel, cutoff_order=args.cutoff_order,
                        calibrate_pitch=args.calibrate_pitch, reference_cylinder=args.reference_cylinder)
    if args.json:
        print(json.dumps(rep, indent=2, allow_nan=False))
        return 0
    print(f"{rep['file']}: {rep['speed_rpm']:.0f} RPM, load {rep['load_frac']:.0%}, {rep['wheel']} wheel, "
          f"cut-off order {rep['cutoff_order']:g}, {rep['n_cycles_used']} cycles")
    print("mean |T_CAD - T_model| over TDC..TDC+120 deg [N m]")
    print(f"{'':8s}" + "".join(f"{'cyl ' + c:>9s}" for c in rep["mean_abs_error_rbm_nm"]))
    for name, key in (("rigid", "mean_abs_error_rbm_nm"), ("dynamic", "mean_abs_error_dcm_nm")):
        print(f"{name:8s}" + "".join(f"{_num(v, '9.0f'):>9s}" for v in rep[key].values()))
    print(f"oscillation frequency of the error [Hz]: rigid {_num(rep['oscillation_frequency_rbm_hz'], '.0f')}, "
          f"dynamic {_num(rep['oscillation_frequency_dcm_hz'], '.0f')}")
    a = rep.get("assumptions", {})
    for ch, text in (a.get("channels") or {}).items():
        print(f"assumed ({ch} not recorded): {text}")
    return 0


def _positive_order(text) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number of engine orders, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a positive number of engine orders, got {text!r}")
    return value


def register(subparsers) -> None:
    """Add the ``torque`` subcommand."""
    p = subparsers.add_parser("torque", help="T_CAD vs rigid-body and dynamic crankshaft model errors")
    p.add_argument("file", help="bench file (NAME.npz)")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.add_argument("--wheel", choices=("optical", "inductive"), default=None,
                   help="which CAD sensor to use (default: optical if recorded, else inductive)")
    p.add_argument("--reference-cylinder", type=int, default=None,
                   help="measured cylinder whose pressure stands in for the others (default 6 if "
                        "measured, else the lowest measured; none measured: model pressures)")
    p.add_argument("--cutoff-order", type=_positive_order, default=15.0,
                   help="low-pass cut-off in engine orders (default: 15)")
    p.add_argument("--calibrate-pitch", action="store_true",
                   help="inductive wheel: learn its tooth angles against the optical disk first")
    p.set_defaults(func=_handler)

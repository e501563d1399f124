"""``vsensor spec`` and ``vsensor modes``: print the engine specification and the torsional
modes of the crankshaft model (thesis Table 3.1, §2.4). Thin: parse, call the package, print.
"""

from __future__ import annotations

import json

import numpy as np

from vsensor.io.engine import EngineFile, load_engine_file
from vsensor.models.crankshaft import TorsionalModel
from vsensor.spec import SOURCES, dc13

__all__ = [
    "spec_report",
    "modes_report",
    "register",
]


def spec_report(spec=None, engine_file=None) -> dict:
    """The specification as JSON-ready dict: ``spec`` (all fields), ``derived`` values in SI
    units, ``units`` of the derived values, and ``sources`` (where each value comes from).

    ``engine_file`` (a path, or an :class:`~vsensor.io.engine.EngineFile`) reports that
    engine instead of the DC13 preset: its sources say which fields the file gives and how
    every other one was filled in (``defaulted`` lists those, as ``vsensor check`` does).
    """
    defaulted = None
    if engine_file is not None:
        ef = engine_file if isinstance(engine_file, EngineFile) else load_engine_file(engine_file)
        spec = ef.spec
        defaulted = dict(ef.defaulted)
        given = f"the engine file {ef.source}"
        sources = {}
        for key in spec.to_dict():
            subs = {k: v for k, v in defaulted.items() if k.startswith(key + ".")}
            if key in defaulted:
                sources[key] = "defaulted: " + str(defaulted[key])
            elif subs:
                sources[key] = f"{given}; defaulted: " + "; ".join(f"{k}: {v}" for k, v in subs.items())
            elif ef.preset and key not in ef.data:
                sources[key] = "DC13-class preset (asked for)"
            else:
                sources[key] = given
    spec = spec or dc13()
    derived = {
        "crank_radius": spec.crank_radius,
        "piston_area": spec.piston_area,
        "displacement": spec.displacement,
        "displacement_dm3": spec.displacement * 1e3,
        "clearance_volume": spec.clearance_volume,
        "m_osc": spec.m_osc,
        "m_rot_per_cyl": spec.m_rot_per_cyl,
        "throw_inertia": spec.throw_inertia,
        "node_names": list(spec.node_names),
        "node_inertias": [float(x) for x in spec.node_inertias],
        "total_inertia": float(np.sum(spec.node_inertias)),
    }
    units = {
        "crank_radius": "m", "piston_area": "m^2", "displacement": "m^3", "displacement_dm3": "dm^3",
        "clearance_volume": "m^3", "m_osc": "kg (Eq. 2.8)", "m_rot_per_cyl": "kg (Eq. 2.9-2.10)",
        "throw_inertia": "kg m^2 (Eq. 2.20)", "node_inertias": "kg m^2", "total_inertia": "kg m^2",
    }
    rep_spec = spec.to_dict()  # the layout fields at their inline defaults are left out
    rep = {"spec": rep_spec, "derived": derived, "units": units,
           "sources": {k: v for k, v in SOURCES.items() if k in rep_spec} if defaulted is None else sources}
    if defaulted is not None:
        rep["defaulted"] = defaulted
        rep["engine_file"] = str(ef.source)
    return rep


def modes_report(spec=None) -> dict:
    """Natural frequencies [Hz] and peak-normalised mode shapes (columns → lists per mode)."""
    spec = spec or dc13()
    m = TorsionalModel(spec)
    modes = m.modes()
    damped = [d for d in m.damped_modes() if d.oscillatory]
    return {
        "frequencies_hz": [float(f) for f in modes.frequencies_hz],
        "mode_shapes": [[float(v) for v in modes.shapes_peak[:, k]] for k in range(len(modes.frequencies_hz))],
        "node_names": list(modes.node_names),
        "first_elastic_hz": modes.first_elastic_hz,
        "damped_modes": [{"natural_hz": d.natural_hz, "damping_ratio": d.damping_ratio} for d in damped],
    }


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, (list, tuple)):
        return "(" + ", ".join(_fmt(x) for x in v) + ")"
    return str(v)


def _cmd_spec(args) -> int:
    rep = spec_report(engine_file=getattr(args, "engine", None))
    if args.json:
        print(json.dumps(rep, indent=2))
        return 0
    print(f"Engine specification: {rep['spec']['name']}  (SI units; see --json for everything)")
    if "engine_file" in rep:
        print(f"from {rep['engine_file']}: {len(rep['defaulted'])} field(s) not given there, "
              "defaulted as the source column says")
    print(f"{'field':<26} {'value':<44} source")
    for key, value in rep["spec"].items():
        if isinstance(value, dict):
            print(f"{key:<26} {'(' + str(len(value)) + ' coefficients)':<44} {rep['sources'].get(key, '')}")
            continue
        print(f"{key:<26} {_fmt(value):<44} {rep['sources'].get(key, '')}")
    print("\nDerived values")
    for key, value in rep["derived"].items():
        print(f"{key:<26} {_fmt(value):<44} {rep['units'].get(key, '')}")
    return 0


def _cmd_modes(args) -> int:
    rep = modes_report()
    if args.json:
        print(json.dumps(rep, indent=2))
        return 0
    names = rep["node_names"]
    print("Undamped natural frequencies of the torsional crankshaft model (K phi = w^2 J phi)")
    print(f"first elastic mode: {rep['first_elastic_hz']:.1f} Hz")
    print(f"{'mode':>4} {'f [Hz]':>9}  " + " ".join(f"{n[:8]:>8}" for n in names))
    for k, (f, shape) in enumerate(zip(rep["frequencies_hz"], rep["mode_shapes"])):
        print(f"{k:>4} {f:>9.1f}  " + " ".join(f"{v:>8.3f}" for v in shape))
    print("\nDamped modes (state-space eigenvalues)")
    for d in rep["damped_modes"]:
        print(f"  {d['natural_hz']:8.1f} Hz   damping ratio {d['damping_ratio']:.4f}")
    return 0


def register(subparsers) -> None:
    """Add the ``spec`` and ``modes`` subcommands."""
    p = subparsers.add_parser("spec", help="print the engine specification (Table 3.1) with sources")
    p.add_argument("--json", action="store_true", help="print JSON: fields, derived values, sources")
    p.add_argument("--engine", metavar="FILE", default=None,
                   help="an engine file (.json or .toml): print that engine's specification, with "
                        "the fields the file gives and how the others were filled in (default: the "
                        "DC13-class preset)")
    p.set_defaults(func=_cmd_spec)
    p = subparsers.add_parser("modes", help="natural frequencies and mode shapes of the crankshaft model")
    p.add_argument("--json", action="store_true", help="print JSON (frequencies_hz, mode_shapes, ...)")
    p.set_defaults(func=_cmd_modes)

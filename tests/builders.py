"""Builders of small synthetic working points for the tests (an engine turning at constant
speed, never the slow test cell), shared by the file-format and CLI tests."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

import vsensor

from vsensor.io.atomic import _json_roundtrip
from vsensor.io.bench import FORMAT_VERSION, BenchData, TruthData, _bench_arrays
from vsensor.models.kinematics import cylinder_angles, cylinder_volume
from vsensor.models.torques import gas_torque, inertia, inertia_derivative_factor
from vsensor.signals.wheel import edge_angles

# ----------------------------------------------------------------------------- builders
def make_bench(rpm: float = 1200.0, load: float = 0.5, n_cycles: int = 2, seed: int = 0,
               cylinders=(1, 6)) -> BenchData:
    """A constant-speed working point: every channel consistent with ``rpm`` exactly."""
    rng = np.random.default_rng(seed)
    spec = vsensor.dc13()
    deg_per_s = rpm * 6.0
    revs = 2 * n_cycles
    opt_deg = np.arange(0, 720 * revs + 1) * 0.5  # 720 edges/rev, one extra at the end
    ind_deg = np.concatenate([r * 360.0 + 3.0 + 6.0 * np.arange(58) for r in range(revs)])
    cam_deg = 700.0 + 720.0 * np.arange(n_cycles)
    grid = np.arange(n_cycles * 7200) * 0.1
    phase = np.deg2rad(grid)
    pressure = {c: 2e5 + 40e5 * np.exp(-((((grid - spec.tdc_deg[c - 1]) + 360) % 720 - 360) / 30) ** 2)
                + 1e3 * rng.standard_normal(grid.size) for c in cylinders}
    return BenchData(
        meta={
            "format_version": FORMAT_VERSION,
            "engine": spec.to_dict(),
            "setpoint": {"rpm": rpm, "load": load},
            "n_cycles": n_cycles,
            "seed": seed,
            "sensors": {
                "optical": {"edges_per_rev": 720, "clock_hz": 80e6, "jitter_s": 0.0},
                "inductive": {"teeth": 60, "missing": 2, "gap_end_deg": 3.0, "clock_hz": 80e6},
                "cam": {"pulse_deg": 700.0},
                "pressure": {"cylinders": list(cylinders), "step_deg": 0.1},
            },
            "source": "tests/io/test_bench_files.py constant-speed constructor",
        },
        optical_edge_times=opt_deg / deg_per_s,
        optical_first_edge_deg=0.0,
        inductive_edge_times=ind_deg / deg_per_s,
        cam_pulse_times=cam_deg / deg_per_s,
        pressure_angle_deg=grid,
        pressure=pressure,
        intake_pressure=2.0e5 + 1e3 * np.sin(6 * phase / 2),
        exhaust_pressure=2.3e5 + 5e3 * np.sin(6 * phase / 2),
        brake_torque=np.full(n_cycles, 1200.0),
        oil_temp_degC=np.full(n_cycles, 90.0),
        coolant_temp_degC=np.full(n_cycles, 85.0),
    )


def make_truth(bench: BenchData) -> TruthData:
    grid = bench.pressure_angle_deg
    t = bench.optical_edge_times
    omega = bench.rpm * 2 * np.pi / 60
    n_nodes = 10
    pressures = np.vstack([2e5 + 40e5 * np.exp(-((((grid - tdc) + 360) % 720 - 360) / 30) ** 2)
                           for tdc in bench.spec.tdc_deg])
    return TruthData(
        meta={"format_version": FORMAT_VERSION, "true_engine": bench.spec.to_dict(),
              "testcell": {"dyno": "ideal"}, "seed": 0},
        pressure_angle_deg=grid,
        pressures=pressures,
        time=t,
        node_angle=np.tile(omega * t, (n_nodes, 1)),
        node_speed=np.full((n_nodes, t.size), omega),
        gas_torque=np.zeros_like(pressures),
        extra={"dyno_torque": np.full(t.size, 1200.0)},
    )


def write_npz(path: Path, arrays: dict, meta: dict | None):
    """Write an npz with plain numpy (the way another tool would)."""
    content = dict(arrays)
    if meta is not None:
        content["meta"] = np.array(json.dumps(meta))
    np.savez(path, **content)
    return path


def bench_content(bench: BenchData) -> tuple[dict, dict]:
    return _bench_arrays(bench), _json_roundtrip(bench.meta)




def unfired_pressures(theta, spec, p_im: float = 101325.0, kappa: float = 1.30):
    """Unfired cylinder pressures [Pa], shape (n_cyl, N), at crank angles ``theta`` [rad]: a
    polytrope (exponent ``kappa``) from ``p_im`` [Pa] at BDC, between the BDCs around each
    cylinder's TDC, ``p_im`` otherwise."""
    phi = np.mod(cylinder_angles(theta, spec) + 2 * math.pi, 4 * math.pi) - 2 * math.pi
    vb = cylinder_volume(-math.pi, spec)
    return np.where(np.abs(phi) <= math.pi, p_im * (vb / cylinder_volume(phi, spec)) ** kappa, p_im)


def simulate_rundown(spec, coef, rpm0: float, rpm_end: float, wheel, kappa: float = 1.30,
                     p_im: float = 101325.0, step_deg: float = 0.5, theta0_deg: float = -37.0,
                     quant: float = 1e-6, tooth_offsets=None, margin_deg: float = 0.0):
    """An engine-off run-down of the rigid crankshaft, by RK4 in angle:
    dt/dθ = 1/ω, dω/dθ = (T_gas − f(θ) ω² − T_f(ω)) / (J(θ) ω), with the unfired gas torque
    (:func:`unfired_pressures`), the crank-slider inertia and its derivative, and the drag
    T_f = a + b ω + c ω² (``coef`` [N m, N m s/rad, N m s²/rad²]), from ``rpm0`` down to
    ``rpm_end`` [1/min].

    Returns ``(edge_times [s], edge_angles [rad])`` of ``wheel``'s edges (from 0.5 s,
    quantised to ``quant`` [s]; ``margin_deg`` [deg] kept clear of the record's ends); a
    tooth with an offset in ``tooth_offsets`` [deg] passes the pickup when the shaft is that
    much further on."""
    h = math.radians(step_deg)
    grid = np.radians(np.arange(0.0, 720.0, 0.5 * step_deg))
    tg = gas_torque(unfired_pressures(grid, spec, p_im, kappa), grid, spec).tolist()
    fj = inertia_derivative_factor(grid, spec).tolist()
    jj = inertia(grid, spec).tolist()
    n = len(tg)
    i0 = int(round(np.mod(theta0_deg, 720.0) / (0.5 * step_deg)))
    a, b, c = coef

    def f(wv, k):
        k %= n
        return (tg[k] - fj[k] * wv * wv - (a + b * wv + c * wv * wv)) / (jj[k] * wv)

    w, w_end = rpm0 * math.pi / 30, rpm_end * math.pi / 30
    t, ts, i = 0.0, [0.0], 0
    while w > w_end:
        k = i0 + 2 * i
        k1 = f(w, k)
        k2 = f(w + 0.5 * h * k1, k + 1)
        k3 = f(w + 0.5 * h * k2, k + 1)
        k4 = f(w + h * k3, k + 2)
        t += h / 6 * (1 / w + 2 / (w + 0.5 * h * k1) + 2 / (w + 0.5 * h * k2) + 1 / (w + h * k3))
        w += h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        ts.append(t)
        i += 1
    th_deg = theta0_deg + step_deg * np.arange(len(ts))
    ang = edge_angles(wheel, theta0_deg + margin_deg, th_deg[-1] - margin_deg)
    true = ang
    if tooth_offsets is not None:
        slot = np.mod(np.round((ang - wheel.gap_end_deg) / wheel.pitch_deg), wheel.positions_per_rev).astype(int)
        true = ang + np.asarray(tooth_offsets)[slot]
    te = np.interp(true, th_deg, np.asarray(ts)) + 0.5
    return np.round(te / quant) * quant, np.radians(ang)

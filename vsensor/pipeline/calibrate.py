"""Calibrate once on the bench, then run crank only: the engine file a few instrumented
working points teach (beyond the thesis).

:func:`calibrate_engine` is what ``vsensor calibrate`` runs. From several bench recordings
of one engine it learns

* the production wheel's tooth-angle errors (:func:`learn_production_wheel`): against the
  bench's optical disk where every file has it (an end-of-line teach-in, every crank
  order), else from the inductive wheel's own edge times at every file together
  (:func:`vsensor.calibration.teeth.learn_wheel_from_benches`, no reference encoder; the
  orders it cannot tell from the engine's motion stay unknown and are listed, and where the
  files have pressure transducers those orders are then learned through the combustion
  model, :func:`learn_balanced_orders`);
* the mechanics of the engine + load-side chain (:func:`vsensor.calibration.mechanics.calibrate_mechanics`)
  from the speed of the wheel the files have, with or without their pressure transducers;
  with them, minimal load sides (a coupling and one driven inertia,
  :func:`vsensor.calibration.mechanics.minimal_load_side`, from the starts of
  :data:`LOAD_SIDE_MODES_HZ`) are calibrated too and one is kept where it beats the
  described load side, or the shaft ending at the flywheel where none is described, on
  the same score as the harmonic limit (``identify_load``);
* a loss map, the identified loss torque [N m] over speed and brake torque
  (:func:`vsensor.calibration.mechanics.fit_loss_map`), which the combustion fit of every
  later estimate with this engine file takes as its loss-torque prior;
* the combustion fit's engine priors (:func:`learn_combustion_priors`): the engine-mean Wiebe
  shape, the trapping factor and the exponents, fitted with the calibration points'
  transducers, in place of the assumed defaults of every later estimate;
* up to which frequency the shaft's description can be trusted (:func:`select_harmonic_limit`):
  the harmonic limit whose crank-only estimates of the calibration points' instrumented
  cylinders come closest to their recordings, applied to every later estimate;
* how far a crank-only estimate's own 1-σ falls short of its error, measured on the
  instrumented cylinders of the calibration points themselves (:func:`sigma_scales`): the
  factors every later crank-only estimate with this engine file widens its 1-σ by.

The result is an engine file (:meth:`EngineCalibration.document`, JSON) that
``vsensor estimate --engine`` and :func:`vsensor.pipeline.bench.estimate_bench` read: the
calibrated :class:`~vsensor.spec.EngineSpec` under ``"engine"``, the learned wheel under
``"identified"."wheel"`` (applied to every bench estimated with it), the loss map under
``"identified"."loss_map"`` (the combustion fit's loss-torque prior), the learned priors under
``"identified"."combustion_priors"``, and what was identified
from which inputs under ``"calibration"``.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np

from vsensor.calibration.mechanics import MECH_PARAMS, MechanicsCalibration, calibrate_mechanics, minimal_load_side
from vsensor.calibration.teeth import ToothCalibration, learn_wheel_from_benches, unidentified_order_amplitude
from vsensor.calibration.wheel import calibrate_inductive
from vsensor.errors import VsensorError
from vsensor.estimators.combustion import LEARNABLE_PRIORS, FitOptions, Problem, first_elastic_mode_hz, measure
from vsensor.estimators.builtin import recorded_cylinder
from vsensor.io.engine import SIGMA_SCALE_KEYS, EngineFile, apply_learned_wheel, load_engine
from vsensor.models.crankshaft import TorsionalModel
from vsensor.pipeline.bench import estimate_bench
from vsensor.spec import engine_with_load
from vsensor.signals.cad import default_wheel

__all__ = ["EngineCalibration", "files_wheel", "learn_production_wheel", "learn_balanced_orders", "order_sigmas",
           "sigma_scales", "select_harmonic_limit", "learn_combustion_priors", "calibrate_engine", "spread_points", "HALF_NORMAL_MEDIAN",
           "HARMONIC_SCORE_UNITS", "HARMONIC_LIMIT_RATIOS", "LOAD_SIDE_MODES_HZ",
           "LOAD_SIDE_PARAMS", "IDENTIFY_LOAD", "load_side_text"]

#: Median of abs(z) for a standard normal z [-]: the median of abs(error) / 1-σ of an honest
#: 1-σ (Φ⁻¹(0.75)).
HALF_NORMAL_MEDIAN = 0.6745


@dataclass
class EngineCalibration:
    """What :func:`calibrate_engine` identified.

    Attributes
    ----------
    mechanics : vsensor.calibration.mechanics.MechanicsCalibration
        The calibrated engine + load-side chain (factors [-] with their 1-σ of the log).
    teeth : vsensor.calibration.teeth.ToothCalibration or None
        The inductive wheel's learned tooth offsets [deg], or None (not learned).
    wheel : str
        The wheel whose speed the mechanics were fitted to.
    transducers : bool
        Whether the recorded cylinder pressures took part.
    sources : list of str
        The bench files (or ``"bench"``) the calibration used.
    time_s : float
        Wall time of the calibration [s].
    wheel_reference : {"optical", "crank"} or None
        What the wheel was learned against (:func:`learn_production_wheel`).
    sigma_scale : dict or None
        Per wheel, the crank-only 1-σ's model-error factors [-] (:func:`sigma_scales`), or
        None (not measured).
    harmonics : dict or None
        The harmonic limit chosen on the recordings (:func:`select_harmonic_limit`), or None
        (not chosen: every harmonic is fitted).
    priors : dict or None
        The combustion fit's priors learned on the recordings' transducers
        (:func:`learn_combustion_priors`), or None (not learned: the defaults).
    load_side : dict or None
        Where a load side was sought (``calibrate_engine(identify_load=...)``): whether a
        minimal one was identified (``identified``) and whether the engine described one
        (``described``), its start and calibrated coupling mode [Hz], its values (SI units)
        and every candidate's score [-]; None where not sought.
    """

    mechanics: MechanicsCalibration
    teeth: ToothCalibration | None
    wheel: str
    transducers: bool
    sources: list = field(default_factory=list)
    time_s: float = 0.0
    wheel_reference: str | None = None
    sigma_scale: dict | None = None
    harmonics: dict | None = None
    priors: dict | None = None
    load_side: dict | None = None

    def learned_wheel(self) -> dict | None:
        """The learned wheel as an engine file stores it (``identified.wheel``).

        Returns
        -------
        dict or None
            ``teeth``, ``missing``, ``gap_end_deg`` [deg], ``tooth_offsets_deg`` and
            ``sigma_deg`` [deg] per tooth position, ``unidentified_orders`` with the tooth
            pattern's expected amplitude there, ``unidentified_order_amplitude_deg`` [deg]
            (:func:`vsensor.calibration.teeth.unidentified_order_amplitude`), the 1-σ [deg] of
            the orders known only that well, ``order_sigma_deg`` (:func:`order_sigmas`), ``files``,
            ``quality`` and ``reference``; None when no wheel was learned.
        """
        if self.teeth is None:
            return None
        w = self.teeth.wheel
        return {"teeth": w.positions_per_rev, "missing": w.missing, "gap_end_deg": w.gap_end_deg,
                "tooth_offsets_deg": [round(float(x), 6) for x in self.teeth.offsets_deg],
                "sigma_deg": [round(float(x), 6) for x in self.teeth.sigma_deg],
                "unidentified_orders": [int(o) for o in self.teeth.unidentified_orders],
                "unidentified_order_amplitude_deg": round(unidentified_order_amplitude(self.teeth), 6),
                "order_sigma_deg": {str(k): round(v, 6) for k, v in order_sigmas(self.teeth).items()},
                "files": list(self.sources), "quality": list(self.teeth.quality),
                "reference": self.wheel_reference,
                "note": ("tooth angle errors of the inductive wheel taught against the optical disk"
                         if self.wheel_reference == "optical" else
                         "tooth angle errors of the inductive wheel learned from its own edge times "
                         "(vsensor.calibration.teeth)"
                         + (", the balanced orders through the combustion model of the recordings with "
                            "their transducers (vsensor.pipeline.calibrate.learn_balanced_orders)"
                            if "balanced" in str(self.wheel_reference) else ""))
                        + "; applied by vsensor estimate --engine"}

    def document(self, benches=None) -> dict:
        """The engine file's content (JSON-ready).

        Parameters
        ----------
        benches : sequence of vsensor.io.bench.BenchData, optional
            The calibrated recordings, to label the per-point loss torques by setpoint.

        Returns
        -------
        dict
            ``{"engine": EngineSpec.to_dict(), "calibration": {...}, "identified": {"wheel": ...,
            "loss_map": ...}}`` (``identified.wheel`` only when a wheel was learned,
            ``identified.loss_map`` — the per-point loss torques [N m] fitted over speed and
            brake torque, :meth:`vsensor.calibration.mechanics.MechanicsCalibration.loss_map` —
            from two working points on; ``identified.harmonics`` — :func:`select_harmonic_limit` —
            and ``identified.sigma_scale`` — :func:`sigma_scales` — where measured;
            ``identified.combustion_priors`` — :func:`learn_combustion_priors` — where learned;
            ``identified.load_side`` where a load side was sought (:func:`calibrate_engine`);
            ``identified`` only when any is there).
        """
        cal = self.mechanics
        labels = ([f"{b.rpm:g} RPM {100 * b.load:g} %" for b in benches] if benches is not None
                  else [str(i) for i in range(len(cal.loss_torques))])
        doc = {"engine": cal.engine.to_dict(),
               "calibration": {"files": list(self.sources), "transducers": self.transducers, "wheel": self.wheel,
                               "factors": {k: {"factor": f, "sigma_log": s} for k, (f, s) in cal.factors().items()},
                               "friction_factor": cal.friction_factor,
                               "loss_torques_nm": dict(zip(labels, cal.loss_torques)),
                               "time_s": self.time_s, "nfev": cal.nfev}}
        wheel = self.learned_wheel()
        ident = {}
        if wheel is not None:
            ident["wheel"] = wheel
        lmap = cal.loss_map()
        if lmap is not None:
            ident["loss_map"] = {**lmap, "files": list(self.sources)}
        if self.harmonics:
            ident["harmonics"] = self.harmonics
        if self.sigma_scale:
            ident["sigma_scale"] = self.sigma_scale
        if self.priors:
            ident["combustion_priors"] = self.priors
        if self.load_side:
            ident["load_side"] = self.load_side
        if ident:
            doc["identified"] = ident
        return doc

    def engine_file(self, benches=None) -> EngineFile:
        """The calibrated engine as :func:`vsensor.io.engine.load_engine` would read it back.

        Parameters
        ----------
        benches : sequence of vsensor.io.bench.BenchData, optional
            As :meth:`document`.

        Returns
        -------
        vsensor.io.engine.EngineFile
            The calibrated spec with the learned wheel, ready for ``estimate_bench(engine=...)``.
        """
        return load_engine(self.document(benches))


def files_wheel(benches, sources=None) -> str:
    """The wheel every recording has: the optical disk where all have it, else the inductive
    wheel.

    Parameters
    ----------
    benches : sequence of vsensor.io.bench.BenchData
        The recordings.
    sources : sequence of str, optional
        Their names, for the message.

    Returns
    -------
    {"optical", "inductive"}
        The shared wheel.

    Raises
    ------
    VsensorError
        The recordings share no wheel.
    """
    kinds = {default_wheel(b) for b in benches}
    if len(kinds) == 1:
        return kinds.pop()
    if all(len(b.inductive_edge_times) for b in benches):
        return "inductive"
    names = ", ".join(str(s) for s in (sources or [b.path or "bench" for b in benches]))
    raise VsensorError(f"the recordings do not share a wheel ({names}): name one")


def learn_production_wheel(benches, reference: str | None = None) -> tuple[ToothCalibration, str]:
    """The inductive wheel's tooth-angle errors from several recordings of one engine.

    Parameters
    ----------
    benches : sequence of vsensor.io.bench.BenchData
        Recordings with the inductive wheel's edge times.
    reference : {"optical", "crank"}, optional
        ``"optical"``: each recording's inductive edges against its optical disk
        (:func:`vsensor.calibration.wheel.calibrate_inductive`), averaged over the recordings
        — every order of the tooth pattern, its mean excepted; ``"crank"``: the wheel's own
        edge times only (:func:`vsensor.calibration.teeth.learn_wheel_from_benches`). Default
        the optical disk where every recording has it.

    Returns
    -------
    (vsensor.calibration.teeth.ToothCalibration, str)
        The learned offsets [deg] with their 1-σ, and the reference used.

    Raises
    ------
    VsensorError
        No recording, one without the inductive wheel, or ``"optical"`` asked for without
        an optical disk.
    """
    benches = list(benches)
    if not benches or not all(len(b.inductive_edge_times) for b in benches):
        raise VsensorError("learning the production wheel needs the inductive wheel's edge times in every recording")
    has_optical = all(len(b.optical_edge_times) >= 2 for b in benches)
    reference = reference or ("optical" if has_optical else "crank")
    if reference == "crank":
        return learn_wheel_from_benches(benches, "inductive"), "crank"
    if reference != "optical":
        raise VsensorError(f"unknown wheel reference {reference!r}: 'optical' or 'crank'")
    if not has_optical:
        raise VsensorError("the optical teach-in needs the optical disk in every recording")
    wheels = [calibrate_inductive(b) for b in benches]
    offs = np.array([w.tooth_offsets_deg for w in wheels], float)
    present = np.arange(wheels[0].edges_per_rev)
    offs[:, present] -= offs[:, present].mean(axis=1, keepdims=True)
    mean = offs.mean(axis=0)
    n = offs.shape[0]
    sigma = offs.std(axis=0, ddof=1) / math.sqrt(n) if n > 1 else np.full(mean.size, float("nan"))
    quality = [] if n > 1 else [{"flag": "single_record", "detail": "one recording: the teach-in's spread is unknown"}]
    records = [{"edges": int(len(b.inductive_edge_times)), "rpm_min": float(b.rpm), "rpm_max": float(b.rpm),
                "deviation_rms_deg": float(np.sqrt(np.mean((o[present] - mean[present]) ** 2)))}
               for b, o in zip(benches, offs)]
    return ToothCalibration(wheel=wheels[0].with_offsets(mean), offsets_deg=mean, sigma_deg=np.nan_to_num(sigma),
                            unidentified_orders=(0,), records=records, quality=quality), "optical"


def order_sigmas(cal: ToothCalibration) -> dict:
    """How uncertain a learned wheel still is at the integer crank orders where that matters.

    Parameters
    ----------
    cal : vsensor.calibration.teeth.ToothCalibration
        A learned wheel.

    Returns
    -------
    dict
        {order k [-]: 1-σ [deg] of the tooth pattern's amplitude at k}: at each unidentified
        order k > 0 the pattern's expected amplitude there
        (:func:`vsensor.calibration.teeth.unidentified_order_amplitude`), at each order learned
        through the combustion model (:func:`learn_balanced_orders`) that estimate's 1-σ;
        the combustion fit widens those speed harmonics' 1-σ by it
        (:func:`vsensor.estimators.combustion.measure`).
    """
    out = {int(r["order"]): float(r["sigma_deg"]) for r in cal.records if "order" in r and "sigma_deg" in r}
    unknown = [int(o) for o in cal.unidentified_orders if int(o) > 0]
    if unknown:
        amp = unidentified_order_amplitude(cal)
        out.update({k: amp for k in unknown})
    return dict(sorted(out.items()))


def _as_learned(cal: ToothCalibration) -> dict:
    """A tooth calibration as :func:`vsensor.io.engine.apply_learned_wheel` takes it."""
    w = cal.wheel
    return {"teeth": w.positions_per_rev, "missing": w.missing,
            "tooth_offsets_deg": [float(x) for x in cal.offsets_deg],
            "order_sigma_deg": {str(k): v for k, v in order_sigmas(cal).items()}}


def learn_balanced_orders(benches, cal: ToothCalibration, spec, opt: FitOptions | None = None,
                          iterations: int = 2) -> ToothCalibration:
    """The tooth pattern at the orders a wheel could not learn from its own edges, learned
    through the combustion model of recordings with pressure transducers (beyond the thesis).

    At a balanced order k (:func:`vsensor.calibration.teeth.balanced_orders`) the cylinders'
    firing and a tooth error both move the speed, once per revolution alike. The recorded
    cylinder pressures pin the combustion, so the combustion fit of each recording
    (:class:`vsensor.estimators.combustion.Problem`, with its transducers, the wheel's
    unknown orders weighed as unknown) models the engine's own motion there, and what it
    leaves is the wheel's: an angle error ε(θ) = Re(E_k e^{jkθ}) [rad] reads as the speed
    harmonic error Δc_{2k} = −j k ω̄ E_k / 2 of the 720° cycle (ω̄ the mean speed
    [rad/s]), the same E_k at every working point. E_k is the inverse-variance weighted
    least-squares estimate over the recordings; the fit is repeated with the wheel so
    corrected (``iterations`` times), as the corrected wheel lets the combustion fit closer.

    Parameters
    ----------
    benches : sequence of vsensor.io.bench.BenchData
        Recordings of the engine with the inductive wheel and at least one pressure
        transducer each.
    cal : vsensor.calibration.teeth.ToothCalibration
        The wheel learned from its own edges (:func:`vsensor.calibration.teeth.learn_tooth_offsets`),
        its ``unidentified_orders`` to be learned.
    spec : vsensor.spec.EngineSpec
        The engine (the data sheet, or calibrated mechanics).
    opt : FitOptions, optional
        The combustion fit's options (default: with the transducers).
    iterations : int
        Fit-and-correct rounds [-].

    Returns
    -------
    vsensor.calibration.teeth.ToothCalibration
        ``cal`` with the balanced orders' content added to ``offsets_deg`` [deg], only the
        mean left in ``unidentified_orders``, and ``records`` extended by the per-order
        estimates (``order``, ``amplitude_deg``, ``sigma_deg``: the scatter over the
        recordings, or the harmonics' noise for one recording).

    Raises
    ------
    VsensorError
        A recording without a pressure transducer.
    """
    benches = list(benches)
    if any(not b.pressure for b in benches):
        raise VsensorError("learning the balanced orders needs a pressure transducer in every recording")
    opt = opt or FitOptions(use_transducers=True)
    orders = [int(k) for k in cal.unidentified_orders if int(k) > 0]
    if not orders:
        return cal
    spec, _ = engine_with_load(spec)
    w = cal.wheel
    n = w.positions_per_rev
    present = np.arange(n - w.missing)
    theta = np.radians(w.gap_end_deg) + 2 * np.pi * present / n  # crank angle of each tooth [rad]
    offs = np.asarray(cal.offsets_deg, float).copy()
    estimates: dict = {}
    for _ in range(max(1, int(iterations))):
        cur = dataclasses.replace(cal, offsets_deg=offs.copy(), wheel=w.with_offsets(offs.copy()))
        learned = _as_learned(cur)
        resid = []  # per recording: (ω̄ [rad/s], meas − model of every harmonic [rad/s], its noise [rad/s])
        for b in benches:
            meas = measure(apply_learned_wheel(b, learned), wheel="inductive")
            pr = Problem(meas, spec, opt)
            r = pr.residual(pr.solve().x)
            nh = opt.n_harm
            d = r[:nh] + 1j * r[nh:2 * nh]
            resid.append((meas.omega_mean, -d / np.where(pr.scale == 0, np.inf, pr.scale),
                          np.asarray(meas.speed_harm_sigma, float)))
        for k in orders:
            m = 2 * k
            if m > opt.n_harm:
                continue
            om = np.array([x[0] for x in resid])
            rk = np.array([x[1][m - 1] for x in resid])
            sk = np.maximum(np.array([x[2][m] for x in resid]), 1e-12)
            a = -0.5j * k * om
            e = np.sum(np.conj(a) * rk / sk ** 2) / np.sum(np.abs(a) ** 2 / sk ** 2)  # [rad]
            offs[present] += np.degrees(np.real(e * np.exp(1j * k * theta)))
            each = rk / a  # each recording's own estimate [rad]
            spread = (float(np.degrees(np.sqrt(np.mean(np.abs(each - e) ** 2) / (len(each) - 1))))
                      if len(each) > 1 else float(np.degrees(sk[0] / abs(a[0]))))
            total = estimates.get(k, 0.0) + e
            estimates[k] = total
            estimates[(k, "sigma")] = spread
    records = list(cal.records) + [{"order": k, "amplitude_deg": float(np.degrees(abs(estimates[k]))),
                                    "sigma_deg": float(estimates[(k, "sigma")]),
                                    "from": f"the combustion fit of {len(benches)} recording(s) with their transducers"}
                                   for k in orders if k in estimates]
    left = tuple(o for o in cal.unidentified_orders if int(o) == 0 or int(o) not in estimates)
    return dataclasses.replace(cal, wheel=w.with_offsets(offs), offsets_deg=offs, unidentified_orders=left,
                               records=records)


#: The error of each quantity that counts as one unit in :func:`select_harmonic_limit`'s
#: score: the book's production targets (net IMEP 3 %, CA50 1.5°, peak pressure 6 %, its
#: location 2°), so that the four quantities weigh alike.
HARMONIC_SCORE_UNITS = {"imep_rel": 0.03, "ca50_deg": 1.5, "p_max_rel": 0.06, "theta_max_deg": 2.0}

#: Candidate harmonic limits of :func:`select_harmonic_limit`, as multiples of the
#: calibrated shaft's first elastic mode [-]; None fits every harmonic.
HARMONIC_LIMIT_RATIOS = (0.8, 0.9, 0.95, 1.0, 1.05, 1.1, 1.2, 1.4, None)


class _Recordings:
    """The calibration points' pegged recordings, analysed once each and reused for every
    estimate set against them: {cylinder: metrics} per bench (the usable recordings only,
    :func:`vsensor.estimators.builtin.recorded_cylinder`) on the estimates' grid."""

    def __init__(self, benches, spec):
        self.benches, self.spec, self._got = list(benches), spec, {}

    def of(self, i: int, grid_deg) -> dict:
        grid, rec = self._got.get(i, (None, None))
        if grid is None or not np.array_equal(grid, grid_deg):
            b = self.benches[i]
            rec = {}
            for c in sorted(int(k) for k in b.pressure):
                _, rm, why = recorded_cylinder(b, self.spec, c, grid_deg)
                if why is None and rm is not None:
                    rec[c] = rm
            self._got[i] = (np.asarray(grid_deg), rec)
        return rec


def _recording_errors(est, recorded: dict) -> list:
    """Per instrumented cylinder (``recorded``: {cylinder: its recording's metrics}), the
    estimate's errors against its pegged recording in the units of
    :data:`HARMONIC_SCORE_UNITS` [-]."""
    out = []
    for c, rm in recorded.items():
        row = est.summary.get(c)
        if row is None:
            continue
        e = {"imep_rel": row["imep_pa"] / rm["imep_net_pa"] - 1.0 if rm["imep_net_pa"] else float("nan"),
             "ca50_deg": row["ca50_deg"] - rm["ca50_deg"],
             "p_max_rel": row["p_max_pa"] / rm["p_max_pa"] - 1.0,
             "theta_max_deg": row["theta_max_deg"] - rm["theta_max_deg"]}
        out.append([abs(e[k]) / u for k, u in HARMONIC_SCORE_UNITS.items()])
    return out


def select_harmonic_limit(benches, engine: EngineFile, wheel: str, ratios=HARMONIC_LIMIT_RATIOS,
                          n_harm: int | None = None) -> dict | None:
    """Up to which frequency the calibrated shaft's description is trusted: chosen on the
    calibration points' own transducers (beyond the thesis).

    Near and above the shaft's first elastic mode the flywheel's response to each throw
    depends on details a lumped description gets wrong — a fluid damper whose stiffness
    grows with frequency, gears, the distribution of stiffness along the shaft — and the
    calibrated factors cannot repair a wrong structure. Harmonics there can move the burn
    more than they inform it. Each candidate limit (``ratios`` × the calibrated first
    mode, :func:`vsensor.estimators.combustion.first_elastic_mode_hz`; None = every
    harmonic) is tried on every calibration point **crank only**, and scored by the mean
    of the instrumented cylinders' errors against their pegged recordings (net IMEP, CA50,
    peak pressure and its location, each in units of :data:`HARMONIC_SCORE_UNITS`). The
    lowest score wins; a tie goes to the limit with more harmonics. Candidates that fit the
    same harmonics at every point are tried once.

    Parameters
    ----------
    benches : sequence of vsensor.io.bench.BenchData
        The calibration recordings with their transducers.
    engine : vsensor.io.engine.EngineFile
        The calibrated engine (without a harmonic limit of its own).
    wheel : {"optical", "inductive"}
        The wheel the crank-only estimates read.
    ratios : sequence of float or None
        Candidate limits as multiples of the first mode [-].
    n_harm : int, optional
        Harmonics of the fit (default ``FitOptions().n_harm``).

    Returns
    -------
    dict or None
        ``f_max_hz`` [Hz] (None: every harmonic), ``first_mode_hz`` [Hz], ``ratio`` [-],
        ``scores`` (one row per candidate tried: ``ratio``, ``f_max_hz``, ``score`` [-],
        ``n_cylinders``), ``wheel`` and ``rule``; None when no recording has a transducer.
    """
    benches = [b for b in benches if b.pressure]
    if not benches:
        return None
    n_harm = FitOptions().n_harm if n_harm is None else int(n_harm)
    f1 = first_elastic_mode_hz(engine.spec)
    recordings = _Recordings(benches, engine.spec)
    rows, seen = [], {}
    for r in ratios:
        f = None if r is None else float(r) * f1
        key = tuple(tuple(k for k in range(1, n_harm + 1) if f is None or k * b.rpm / 120.0 <= f) for b in benches)
        if key in seen:
            continue
        errs = []
        for i, b in enumerate(benches):
            est = estimate_bench(b, wheel=wheel, transducers=False, engine=engine,  # the file's loss map added
                                 fit_options=FitOptions(f_max_hz=f, mode_check=False))  # its flags unread here
            errs += _recording_errors(est, recordings.of(i, est.grid_deg))
        e = np.array(errs, float)
        score = float(np.nanmean(e)) if e.size else float("nan")
        seen[key] = len(rows)
        rows.append({"ratio": r, "f_max_hz": None if f is None else round(f, 3), "score": round(score, 5),
                     "n_cylinders": int(e.shape[0]) if e.size else 0})
    finite = [x for x in rows if math.isfinite(x["score"])]
    if not finite:
        return None
    best = min(finite, key=lambda x: (x["score"], -(np.inf if x["ratio"] is None else x["ratio"])))
    return {"f_max_hz": best["f_max_hz"], "ratio": best["ratio"], "first_mode_hz": round(f1, 3), "wheel": wheel,
            "scores": rows,
            "rule": "the harmonic limit (a multiple of the calibrated first elastic mode, or none) whose crank-only "
                    "estimates of the calibration points' instrumented cylinders come closest to their pegged "
                    "recordings (mean error in units of 3 % IMEP, 1.5 deg CA50, 6 % peak pressure, 2 deg its "
                    "location; vsensor.pipeline.calibrate.select_harmonic_limit)"}


def sigma_scales(benches, engine: EngineFile, wheels=("inductive", "optical"), min_samples: int = 4) -> dict:
    """How far a crank-only estimate's own 1-σ falls short of its error, per wheel, measured
    on the instrumented cylinders of the calibration points (beyond the thesis).

    The combustion fit's 1-σ (Gauss–Newton covariance, delta method) says what the speed
    noise and the priors leave open. It cannot see the error of the model itself — a single
    Wiebe against a pilot-plus-main burn, the shaft's description near its first mode —
    which explains the speed harmonics equally well with a different trace. That error is
    measured where the truth is at hand: at every calibration point each cylinder with a
    transducer is estimated **crank only** with the calibrated engine ``engine`` and set
    against its own pegged, cycle-averaged recording
    (:func:`vsensor.estimators.builtin.recorded_cylinder`). For each quantity the ratios
    r = abs(estimate − recording) / 1-σ are collected, and the factor is

        f = max(1, median(r) / Φ⁻¹(0.75)),

    the widening that makes the median ratio that of a normal error
    (:data:`HALF_NORMAL_MEDIAN`); the median, not a high quantile, because a handful of
    cylinders at the map's corners (where the calibration points are chosen,
    :func:`spread_points`) would otherwise set it. A 1-σ is never narrowed. The calibration
    points are in the sample that calibrated the mechanics, but they sit at the map's
    edges, where the model is worst: the factors are an upper bound for points inside the
    map rather than a tuned value.

    Parameters
    ----------
    benches : sequence of vsensor.io.bench.BenchData
        The calibration recordings, with their pressure transducers.
    engine : vsensor.io.engine.EngineFile
        The calibrated engine (:meth:`EngineCalibration.engine_file`).
    wheels : sequence of str
        The wheels to measure for (only those every recording has).
    min_samples : int
        Fewest cylinder ratios per quantity for a factor [-]; below it none is given.

    Returns
    -------
    dict
        ``{wheel: {"scale": {key: factor [-]}, "ratios": {key: [r, ...]}, "n": samples,
        "points": ["rpm RPM load %", ...], "rule": ...}}`` for the keys of
        :data:`vsensor.io.engine.SIGMA_SCALE_KEYS` (net IMEP [Pa], CA50 [deg], peak pressure
        [Pa], its location [deg]); empty when the recordings have no transducer.
    """
    benches = [b for b in benches if b.pressure]
    rec_key = {"imep_pa": "imep_net_pa"}
    recordings = _Recordings(benches, engine.spec)
    out = {}
    for wheel in wheels:
        if not benches or not all(len(b.optical_edge_times if wheel == "optical" else b.inductive_edge_times)
                                   for b in benches):
            continue
        ratios = {k: [] for k in SIGMA_SCALE_KEYS}
        for i, b in enumerate(benches):
            est = estimate_bench(b, wheel=wheel, transducers=False, engine=engine,
                                 fit_options=FitOptions(mode_check=False))  # the flags are not read here
            for c, rm in recordings.of(i, est.grid_deg).items():
                row = est.summary.get(c)
                if row is None:
                    continue
                for k in SIGMA_SCALE_KEYS:
                    v, s, t = row.get(k), (row.get("sigma") or {}).get(k), rm.get(rec_key.get(k, k))
                    if all(x is not None and math.isfinite(x) for x in (v, s, t)) and s > 0:
                        ratios[k].append(abs(v - t) / s)
        scale = {k: round(max(1.0, float(np.median(r)) / HALF_NORMAL_MEDIAN), 4)
                 for k, r in ratios.items() if len(r) >= min_samples}
        if scale:
            out[wheel] = {"scale": scale, "ratios": {k: [round(x, 4) for x in r] for k, r in ratios.items()},
                          "n": max(len(r) for r in ratios.values()),
                          "points": [f"{b.rpm:g} RPM {100 * b.load:g} %" for b in benches],
                          "rule": "max(1, median(|crank-only estimate - pegged recording| / its 1-sigma) / 0.6745) "
                                  "over the calibration points' instrumented cylinders "
                                  "(vsensor.pipeline.calibrate.sigma_scales)"}
    return out


def _engine_mean_m(fit, n: int) -> tuple[float, float]:
    """The engine-mean Wiebe shape [-] of a fit and its own 1-σ [-] (its covariance)."""
    m = float(np.mean(fit.params[:, 2]))
    if fit.cov is None:
        return m, float("nan")
    idx = 4 * np.arange(n) + 2
    return m, float(math.sqrt(max(float(np.sum(fit.cov[np.ix_(idx, idx)])) / n**2, 0.0)))


def learn_combustion_priors(benches, engine: EngineFile, wheel: str, min_points: int = 2) -> dict | None:
    """The combustion fit's engine priors, learned on the calibration points' transducers
    (beyond the thesis).

    The priors of :data:`vsensor.estimators.combustion.LEARNABLE_PRIORS` — the engine-mean
    Wiebe shape m, the trapping factor c_ivc (p_IVC = c_ivc p_int) and the exponents γ_c,
    γ_e — are properties of the engine and of how the single-zone model stands for it, not
    of one working point; their defaults are assumed for any diesel. Crank only, the speed
    harmonics tell them poorly, so the prior decides; with a transducer the pressure trace
    tells them well. Each calibration point is fitted **with** its transducers on the
    calibrated engine ``engine``, and for each parameter

        mean = the mean over the points,   σ² = s² + mean(σ_fit²),

    s the spread over the points (a load- or speed-dependent value shows there) and σ_fit
    each fit's own 1-σ (its covariance); σ is never wider than the default's (the data
    narrow a prior, never widen it). On the test cell's three engines the defaults
    (c_ivc 1.0 ± 0.05, m 1.0 ± 0.5) sit 1–2 of their σ from what the transducers say
    (c_ivc 1.05–1.08, m 1.1–1.7), and a crank-only fit pulled to them misplaces the burn:
    peak pressure low and late at high speed.

    Parameters
    ----------
    benches : sequence of vsensor.io.bench.BenchData
        The calibration recordings, with their pressure transducers.
    engine : vsensor.io.engine.EngineFile
        The calibrated engine (:meth:`EngineCalibration.engine_file`, without learned priors).
    wheel : {"optical", "inductive"}
        The wheel the fits read.
    min_points : int
        Fewest recordings with transducers [-]; below it nothing is learned (no spread).

    Returns
    -------
    dict or None
        ``{"priors": {field: [mean, σ]}, "defaults": {field: [mean, σ]}, "values": {field:
        [value per point]}, "points": ["rpm RPM load %", ...], "wheel", "rule"}`` (all
        dimensionless), or None with fewer than ``min_points`` recordings with transducers.
    """
    benches = [b for b in benches if b.pressure]
    if len(benches) < max(2, int(min_points)):
        return None
    defaults = FitOptions()
    vals = {k: [] for k in LEARNABLE_PRIORS}
    own = {k: [] for k in LEARNABLE_PRIORS}
    glob_index = {"prior_c_ivc": 0, "prior_gamma_c": 1, "prior_gamma_e": 2}
    for b in benches:
        fit = estimate_bench(b, wheel=wheel, transducers=True, engine=engine).combustion
        n = int(fit.params.shape[0])
        m, sm = _engine_mean_m(fit, n)
        vals["prior_m"].append(m)
        own["prior_m"].append(sm)
        for k, i in glob_index.items():
            vals[k].append(float(fit.glob[i]))
            own[k].append(float(math.sqrt(fit.cov[4 * n + i, 4 * n + i])) if fit.cov is not None else float("nan"))
    priors = {}
    for k in LEARNABLE_PRIORS:
        v, sv = np.array(vals[k]), np.array(own[k])
        if not np.all(np.isfinite(v)):
            continue
        own_var = float(np.mean(sv[np.isfinite(sv)] ** 2)) if np.any(np.isfinite(sv)) else 0.0
        sigma = math.sqrt(float(np.var(v, ddof=1)) + own_var)
        sigma = min(sigma, float(getattr(defaults, k)[1]))
        if sigma > 0:
            priors[k] = [round(float(v.mean()), 5), round(sigma, 5)]
    if not priors:
        return None
    return {"priors": priors, "defaults": {k: list(getattr(defaults, k)) for k in priors},
            "values": {k: [round(x, 5) for x in vals[k]] for k in priors},
            "points": [f"{b.rpm:g} RPM {100 * b.load:g} %" for b in benches], "wheel": wheel,
            "rule": "mean over the calibration points of the fit with their transducers; 1-sigma^2 = spread^2 + "
                    "mean(fit's own 1-sigma^2), at most the default's (vsensor.pipeline.calibrate.learn_combustion_priors)"}


#: Start frequencies [Hz] of the coupling mode of the minimal load sides
#: (:func:`vsensor.calibration.mechanics.minimal_load_side`) tried for an engine described
#: without one: octaves over the range of flexible couplings and drivelines (a vehicle
#: driveline's shuffle mode at a few hertz, a dynamometer's rubber coupling at 5–30 Hz).
LOAD_SIDE_MODES_HZ = (4.0, 8.0, 16.0, 32.0)

#: When :func:`calibrate_engine` seeks a minimal load side (``identify_load``): for every
#: engine, only for one described without a load side, or never.
IDENTIFY_LOAD = ("always", "missing", "never")

#: The minimal load side's parameters identified with the mechanics (whatever ``names`` asks):
#: the coupling's stiffness and damping and the driven inertia.
LOAD_SIDE_PARAMS = ("coupling_stiffness", "coupling_damping", "dyno_inertia")


def _score(cal: "EngineCalibration") -> float:
    """The best harmonic-limit score [-] of a calibration (its crank-only estimates of the
    calibration points' instrumented cylinders against their recordings)."""
    return min(float(r["score"]) for r in cal.harmonics["scores"] if math.isfinite(r["score"]))


def _coupling_mode_hz(spec) -> float | None:
    """The lowest elastic mode [Hz] of an engine with its load side, its speed controller
    left out (the coupling mode), or None without one."""
    if spec.load is None:
        return None
    free = spec.replace(load=dataclasses.replace(spec.load, kp=0.0, ki=0.0))  # the controller's own mode left out
    f = TorsionalModel(free, with_load=True).modes().frequencies_hz
    f = f[f > 0]
    return float(f[0]) if f.size else None


def _identify_load_side(cal: "EngineCalibration", spec, calibrated, learned,
                        described: bool = False) -> "EngineCalibration":
    """The calibration ``cal`` of ``spec`` (with its ``described`` load side, else none) or,
    where it scores better, the calibration with the best minimal load side
    (:data:`LOAD_SIDE_MODES_HZ`; ``calibrated(base, minimal, screen)`` makes and scores
    each, ``learned(c)`` gives the kept one its own priors and harmonic limit); the
    result's ``load_side`` says which, and every candidate's score."""
    rows = [{"start_hz": None, "score": round(_score(cal), 5), "coupling_mode_hz": None,
             "cost": round(cal.mechanics.cost, 3)}]
    cands = [cal]
    for f in LOAD_SIDE_MODES_HZ:
        base = spec.replace(load=minimal_load_side(spec, f))
        try:  # scored with the base calibration's learned priors
            c = calibrated(base, minimal=True, screen=cal)
        except VsensorError:  # a start the joint fit cannot take: reported, not used
            c = None
        if c is None or c.harmonics is None:
            rows.append({"start_hz": f, "score": None, "coupling_mode_hz": None, "cost": None})
            continue
        rows.append({"start_hz": f, "score": round(_score(c), 5),
                     "coupling_mode_hz": round(_coupling_mode_hz(c.mechanics.engine), 3),
                     "cost": round(c.mechanics.cost, 3)})
        cands.append(c)
    scored = [r for r in rows if r["score"] is not None]
    best = min(range(len(scored)), key=lambda i: (scored[i]["score"], i))  # a tie keeps the base
    chosen = scored[best]
    # the kept candidate's mechanics as screened, with its own priors and harmonic limit
    out = cal if best == 0 else learned(cands[best])
    load = out.mechanics.engine.load
    if described:
        rows[0]["coupling_mode_hz"] = round(_coupling_mode_hz(cal.mechanics.engine), 3)
    out.load_side = {
        "identified": chosen["start_hz"] is not None, "described": bool(described),
        "start_hz": chosen["start_hz"], "coupling_mode_hz": chosen["coupling_mode_hz"],
        "values": None if load is None else {k: float(v) for k, v in dataclasses.asdict(load).items()},
        "candidates": rows,
        "rule": ("the described load side" if described else "the engine description has no load side")
                + ": minimal load sides (a coupling and one driven inertia, "
                "vsensor.calibration.mechanics.minimal_load_side) from coupling-mode starts of "
                + ", ".join(f"{x:g}" for x in LOAD_SIDE_MODES_HZ) + " Hz, each calibrated with the mechanics; the "
                "one whose crank-only estimates of the calibration points' instrumented cylinders come closest to "
                "their pegged recordings (the harmonic limit's score, with the base calibration's learned "
                "priors; the kept one then learns its own) is kept where it beats "
                + ("the described load side" if described else "the shaft ending at the flywheel")
                + " (candidate start_hz null; vsensor.pipeline.calibrate.calibrate_engine)"}
    return out


def load_side_text(tab: dict) -> str:
    """One line saying what the load-side search decided (``EngineCalibration.load_side``,
    an engine file's ``identified.load_side``).

    Parameters
    ----------
    tab : dict
        The search's table: ``identified``, ``described``, ``coupling_mode_hz`` [Hz] and
        ``candidates`` (``start_hz`` [Hz] or None for the base, ``score`` [-]).

    Returns
    -------
    str
        E.g. ``"identified: a coupling and one driven inertia, coupling mode 12.3 Hz; score
        0.363 against 0.489 with the shaft ending at the flywheel (starts: 4 Hz 0.484, ...)"``.
    """
    rows = tab["candidates"]
    tried = ", ".join(f"{r['start_hz']:g} Hz {r['score']:.3f}" for r in rows
                      if r["start_hz"] is not None and r["score"] is not None)
    base = "the described load side" if tab.get("described") else "the shaft ending at the flywheel"
    none = rows[0]["score"]
    if tab["identified"]:
        best = min(r["score"] for r in rows if r["score"] is not None)
        return (f"identified: a coupling and one driven inertia, coupling mode {tab['coupling_mode_hz']:.1f} Hz; "
                f"score {best:.3f} against {none:.3f} with {base} (starts: {tried})")
    return f"{base} kept (score {none:.3f}; minimal load sides from the starts scored {tried})"


def calibrate_engine(benches, engine=None, wheel: str | None = None, transducers: bool = True,
                     names=MECH_PARAMS, learn_wheel: bool = True, sources=None,
                     measure_sigma_scale: bool = True, select_harmonics: bool = True,
                     learn_priors: bool = True, identify_load: str = "always") -> EngineCalibration:
    """Learn the production wheel and the mechanics from several recordings of one engine.

    Parameters
    ----------
    benches : sequence of vsensor.io.bench.BenchData
        Two or more working points of the engine (more speeds and loads identify more).
    engine : EngineSpec or vsensor.io.engine.EngineFile, optional
        The base engine; default the first recording's.
    wheel : {"optical", "inductive"}, optional
        The wheel whose speed the mechanics are fitted to; default :func:`files_wheel`.
    transducers : bool
        Let the recorded cylinder pressures take part in the mechanical calibration.
    names : tuple of str
        The mechanical parameters to identify (:data:`vsensor.calibration.mechanics.MECH_PARAMS`).
    learn_wheel : bool
        Learn the inductive wheel's tooth offsets from the recordings, where all have it
        (:func:`learn_production_wheel`).
    sources : sequence of str, optional
        The recordings' file names (recorded in the engine file).
    measure_sigma_scale : bool
        Measure how far the crank-only 1-σ falls short of its error on the recordings'
        transducers (:func:`sigma_scales`; with ``transducers`` and recorded pressures only).
    select_harmonics : bool
        Choose the harmonic limit up to which the calibrated shaft is trusted on the
        recordings' transducers (:func:`select_harmonic_limit`, on the production wheel where
        the files have it; with ``transducers`` and recorded pressures only).
    learn_priors : bool
        Learn the combustion fit's engine priors (Wiebe shape, trapping factor, exponents)
        on the recordings' transducers (:func:`learn_combustion_priors`, before the harmonic
        limit and the 1-σ scale are chosen with them; with ``transducers`` and recorded
        pressures only).
    identify_load : {"always", "missing", "never"}
        Identify a minimal load side from the recordings — for every engine (``"always"``,
        also against a described one) or only for an engine described without one
        (``"missing"``) — where it brings the calibration points' crank-only estimates
        closer to their transducers (the minimal load sides of
        :func:`vsensor.calibration.mechanics.minimal_load_side` from each start of
        :data:`LOAD_SIDE_MODES_HZ`, its :data:`LOAD_SIDE_PARAMS` identified with ``names``,
        each calibrated and scored as the harmonic limit is, the
        best kept when it beats the shaft ending at the flywheel or the described load side;
        with ``transducers`` and recorded pressures only); else the shaft ends at the
        flywheel and a described load side is used as it is.

    Returns
    -------
    EngineCalibration
        The calibrated mechanics, the learned wheel and what was used.

    Raises
    ------
    VsensorError
        No recording, recordings of different engines, an unknown parameter name or
        ``identify_load`` value.
    """
    benches = list(benches)
    if not benches:
        raise VsensorError("calibrate_engine needs at least one recording")
    sources = [str(s) for s in (sources or [b.path or f"bench {i}" for i, b in enumerate(benches)])]
    n_cyl = {b.spec.n_cyl for b in benches}
    if len(n_cyl) > 1:
        raise VsensorError(f"the recordings are of engines with {sorted(n_cyl)} cylinders: calibrate one engine")
    bad = [n for n in names if n not in MECH_PARAMS]
    if bad:
        raise VsensorError(f"unknown mechanical parameters {bad}; choose from {', '.join(MECH_PARAMS)}")
    if identify_load not in IDENTIFY_LOAD:
        raise VsensorError(f"identify_load must be one of {', '.join(map(repr, IDENTIFY_LOAD))}, got {identify_load!r}")
    if isinstance(engine, EngineFile):
        engine = engine.spec
    spec = benches[0].spec if engine is None else engine
    wheel = wheel or files_wheel(benches, sources)
    t0 = time.perf_counter()
    raw = list(benches)
    teeth, reference = None, None
    if learn_wheel and all(len(b.inductive_edge_times) for b in benches):
        teeth, reference = learn_production_wheel(benches)
        if reference == "crank" and transducers and all(b.pressure for b in benches):
            # the orders the edges alone cannot tell, through the combustion model (data sheet)
            teeth = learn_balanced_orders(benches, teeth, spec)
            reference = "crank, balanced orders through the combustion model"
        benches = [apply_learned_wheel(b, _as_learned(teeth), "the recordings") for b in benches]
    meas = [measure(b, wheel=wheel) for b in benches]
    prod = "inductive" if all(len(b.inductive_edge_times) for b in raw) else wheel
    instrumented = transducers and all(b.pressure for b in raw)  # each step adds to the engine file the next uses

    def calibrated(base, minimal: bool = False, screen: EngineCalibration | None = None) -> EngineCalibration:
        """The mechanics, priors and harmonic limit on the base engine ``base`` (with a
        ``minimal`` load side, its own parameters identified with ``names``). A candidate
        only to be scored (``screen``: the calibration it competes with) borrows that one's
        learned priors."""
        own = tuple(names) + (tuple(k for k in LOAD_SIDE_PARAMS if k not in names) if minimal else ())
        mech = calibrate_mechanics(meas, base, FitOptions(use_transducers=transducers), names=own)
        if not all(math.isfinite(f) for f, _ in mech.factors().values()):
            raise VsensorError("the mechanical calibration did not converge to finite factors")
        c = EngineCalibration(mechanics=mech, teeth=teeth, wheel=wheel, transducers=transducers,
                              sources=sources, wheel_reference=reference)
        return learned(c, screen)

    def learned(c: EngineCalibration, screen: EngineCalibration | None = None) -> EngineCalibration:
        """``c`` with its learned priors (``screen``'s where given) and its harmonic limit,
        each learned on the engine file without what ``c`` had (a screened candidate's)."""
        c.priors = c.harmonics = None
        if screen is not None:
            c.priors = screen.priors
        elif learn_priors and instrumented:
            c.priors = learn_combustion_priors(raw, c.engine_file(raw), prod)
        if (select_harmonics or need_load) and instrumented:  # the score of a load side, where not kept
            c.harmonics = select_harmonic_limit(raw, c.engine_file(raw), prod,
                                                ratios=HARMONIC_LIMIT_RATIOS if select_harmonics else (None,))
        return c

    described = engine_with_load(spec)[0].load is not None
    need_load = instrumented and (identify_load == "always" or (identify_load == "missing" and not described))
    cal = calibrated(spec)
    if need_load and cal.harmonics:
        cal = _identify_load_side(cal, spec, calibrated, learned, described)
    if not select_harmonics:
        cal.harmonics = None
    if measure_sigma_scale and instrumented:
        cal.sigma_scale = sigma_scales(raw, cal.engine_file(raw)) or None
    cal.time_s = time.perf_counter() - t0
    return cal


def spread_points(setpoints, n: int = 4) -> list:
    """A few working points spread over the map, to calibrate on (the rest held out).

    The points are ordered by speed and ``n`` of them taken at evenly spaced ranks; at each
    the load alternates between the highest and the lowest load of that speed, so that the
    calibration sees both ends of speed and load.

    Parameters
    ----------
    setpoints : sequence of (float, float)
        (speed [RPM], load [-]) of every available working point.
    n : int
        How many to choose.

    Returns
    -------
    list of (float, float)
        The chosen setpoints, at most ``len(setpoints)``.
    """
    pts = sorted({(float(r), float(l)) for r, l in setpoints})
    speeds = sorted({r for r, _ in pts})
    if len(pts) <= n:
        return pts
    ranks = np.unique(np.round(np.linspace(0, len(speeds) - 1, n)).astype(int))
    out = []
    for i, k in enumerate(ranks):
        loads = sorted(l for r, l in pts if r == speeds[k])
        out.append((speeds[k], loads[-1] if i % 2 == 0 else loads[0]))
    return out

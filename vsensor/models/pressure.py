"""Simple parametric cylinder-pressure models (thesis §2.5, beyond its equations).

The separation (Eq. 5.3) must know the pressures of the cylinders it does not estimate,
and the per-cycle estimator needs the shape of a firing's work. This module gives them
without a transducer:

* :class:`PressureModel` — a single-zone trace of one cylinder at its own angle: polytropic
  compression and expansion between IVC and EVO, a Wiebe-shaped combustion term, an
  exponential blow-down after EVO and the manifold pressures during gas exchange (all
  parameters assumed data-sheet values, thesis §2.1.1 and §2.5 where it gives them);
* :func:`model_pressures` — that trace for every cylinder on the engine grid, its
  combustion amplitude solved for a target net IMEP;
* :func:`torque_balance_imep` — the net IMEP the mean torque balance asks of every
  cylinder (Eq. 4.1 inverted);
* :func:`shifted_pressures` — one measured cylinder's cycle standing in for all, shifted by
  the TDC differences (the thesis's use of cylinder 6, §2.5);
* :func:`cycle_imep` — the closed-cycle work ∮ p dV / V_d (volume of Eq. 2.2) that sizes
  the models.

Physics only: nothing here reads a file or analyses a measured trace (that is
:mod:`vsensor.analysis`, which may use these models, never the reverse).

Units: Pa, m³, N m; angles in rad unless the name ends in ``_deg``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vsensor.conventions import CYCLE_DEG, own_angle_deg, reference_angle_deg
from vsensor.errors import VsensorError
from vsensor.models.kinematics import cylinder_volume
from vsensor.spec import EngineSpec

__all__ = [
    "PressureModel",
    "cycle_imep",
    "torque_balance_imep",
    "model_pressures",
    "shifted_pressures",
]


# ----------------------------------------------------------------------------- pressure model
@dataclass(frozen=True)
class PressureModel:
    """Simple single-zone pressure model of one cylinder at its own angle (all assumed).

    Compression/expansion polytrope p_mot = p_ivc (V_ivc/V)^κ from IVC to EVO; combustion
    term A·x_b(φ)·(V_c/V)^κ_e with a Wiebe burned fraction x_b; exponential blow-down
    after EVO to the exhaust manifold pressure; intake manifold pressure from gas-exchange
    TDC to IVC. Angles in deg (own angle, 0 = firing TDC), exponents dimensionless.

    Attributes
    ----------
    ivc_deg : float
        Inlet valve closing [deg own angle]; thesis §2.1.1: just before BDC (assumed value).
    evo_deg : float
        Exhaust valve opening [deg own angle]; thesis §2.1.1: about 140° after TDC.
    kappa : float
        Polytropic exponent [-] of the motored compression and expansion (assumed).
    kappa_e : float
        Polytropic exponent [-] of the burned-gas expansion (assumed).
    soc_deg : float
        Start of combustion [deg own angle]; thesis §2.5: about 5° before TDC.
    duration_deg : float
        Combustion duration [deg]; thesis §2.5: finished about 40° after TDC.
    wiebe_a : float
        Wiebe efficiency parameter a [-] (assumed).
    wiebe_m : float
        Wiebe form factor m [-] (assumed).
    blowdown_deg : float
        Decay angle [deg] of the exponential blow-down after EVO (assumed).
    """

    ivc_deg: float = -185.0  # thesis §2.1.1: intake valve closes just before BDC (assumed value)
    evo_deg: float = 140.0  # thesis §2.1.1: exhaust valve opens appr. 140° after TDC
    kappa: float = 1.36  # polytropic exponent of the motored compression/expansion, assumed
    kappa_e: float = 1.30  # polytropic exponent of the burned-gas expansion, assumed
    soc_deg: float = -5.0  # thesis §2.5: combustion starts ~5° before TDC
    duration_deg: float = 45.0  # thesis §2.5: finishes ~40° after TDC
    wiebe_a: float = 5.0  # Wiebe efficiency parameter, assumed
    wiebe_m: float = 2.0  # Wiebe form factor, assumed
    blowdown_deg: float = 15.0  # blow-down decay angle after EVO, assumed

    def _parts(self, theta_i, spec: EngineSpec):
        phi = own_angle_deg(np.rad2deg(np.asarray(theta_i, dtype=float)))
        vol = cylinder_volume(np.deg2rad(phi), spec)
        v_ivc = float(cylinder_volume(math.radians(self.ivc_deg), spec))
        v_evo = float(cylinder_volume(math.radians(self.evo_deg), spec))
        vc = spec.clearance_volume
        x = np.clip((phi - self.soc_deg) / self.duration_deg, 0.0, None)
        xb = 1.0 - np.exp(-self.wiebe_a * x ** (self.wiebe_m + 1.0))
        mot = (v_ivc / vol) ** self.kappa
        comb = xb * (vc / vol) ** self.kappa_e
        xb_evo = 1.0 - math.exp(-self.wiebe_a * max((self.evo_deg - self.soc_deg) / self.duration_deg, 0.0)
                                ** (self.wiebe_m + 1.0))
        mot_evo = (v_ivc / v_evo) ** self.kappa
        comb_evo = xb_evo * (vc / v_evo) ** self.kappa_e
        decay = np.exp(-(phi - self.evo_deg) / self.blowdown_deg)
        closed = (phi >= self.ivc_deg) & (phi < self.evo_deg)
        exhaust = phi >= self.evo_deg
        return phi, closed, exhaust, mot, comb, mot_evo, comb_evo, decay

    def pressure(self, theta_i, spec: EngineSpec, p_intake: float, p_exhaust: float,
                 amplitude: float = 0.0) -> np.ndarray:
        """Cylinder pressure [Pa] at own angle ``theta_i`` [rad]: p = base + A·shape.

        Parameters
        ----------
        theta_i : float or ndarray
            The cylinder's own crank angle [rad] (0 at its firing TDC), any shape.
        spec : EngineSpec
            Engine geometry (cylinder volume, clearance volume [m³]).
        p_intake : float
            Intake-manifold pressure [Pa] (also the pressure at IVC).
        p_exhaust : float
            Exhaust-manifold pressure [Pa].
        amplitude : float
            Combustion amplitude A [Pa] scaling the combustion term (0 = motored).

        Returns
        -------
        ndarray
            Cylinder pressure [Pa], the shape of ``theta_i``.
        """
        base, shape = self.parts(theta_i, spec, p_intake, p_exhaust)
        return base + amplitude * shape

    def parts(self, theta_i, spec: EngineSpec, p_intake: float, p_exhaust: float):
        """The motored pressure and the combustion shape, so that p = base + A·shape.

        Parameters
        ----------
        theta_i : float or ndarray
            The cylinder's own crank angle [rad] (0 at its firing TDC), any shape.
        spec : EngineSpec
            Engine geometry (cylinder volume, clearance volume [m³]).
        p_intake : float
            Intake-manifold pressure [Pa] (also the pressure at IVC).
        p_exhaust : float
            Exhaust-manifold pressure [Pa].

        Returns
        -------
        base : ndarray
            Motored pressure [Pa], the shape of ``theta_i``.
        shape : ndarray
            Combustion shape [-] x_b (V_c/V)^κ_e (blown down after EVO), the shape of
            ``theta_i``; multiplied by the amplitude [Pa] it is the combustion's pressure.
        """
        phi, closed, exhaust, mot, comb, mot_evo, comb_evo, decay = self._parts(theta_i, spec)
        base = np.where(closed, p_intake * mot, p_intake)
        base = np.where(exhaust, p_exhaust + (p_intake * mot_evo - p_exhaust) * decay, base)
        shape = np.where(closed, comb, 0.0)
        shape = np.where(exhaust, comb_evo * decay, shape)
        return base, shape


def torque_balance_imep(brake_torque: float, spec: EngineSpec, *, t_fric: float, t_aux: float) -> float:
    """Net IMEP [Pa] every cylinder must deliver for the mean torque balance.

    IMEP = 4π (T_load + T_fric + T_aux)/V_D (Eq. 4.1 inverted, four-stroke: n_r = 2).

    Parameters
    ----------
    brake_torque : float
        Mean load (brake) torque T_load [N m].
    spec : EngineSpec
        The engine: displaced volume V_D [m³] of all cylinders.
    t_fric : float
        Mean friction torque [N m] (positive, resisting).
    t_aux : float
        Mean auxiliary torque [N m] (positive, resisting).

    Returns
    -------
    float
        Net IMEP [Pa].
    """
    return 4.0 * math.pi * (brake_torque + t_fric + t_aux) / spec.displacement


def cycle_imep(p, phi_deg, spec: EngineSpec) -> float:
    """Net IMEP [Pa] of one full, periodic cycle of a model trace at the cylinder's own angle.

    The closed-cycle work ∮ p dV over the displacement per cylinder, a periodic trapezoid
    (the loop closes from the last sample back to the first) with the volume of
    Eq. (2.2) through V = V_c + A_p s — the same rule, sample for sample, as
    :func:`vsensor.analysis.imep` of a full cycle, which checks and analyses measured
    traces.

    Parameters
    ----------
    p : array_like, shape (N,)
        Cylinder pressure [Pa].
    phi_deg : array_like, shape (N,)
        Own crank angle of the samples [deg] (0 = the cylinder's firing TDC), in any order;
        once sorted a uniform grid covering the 720 deg cycle once.
    spec : EngineSpec
        The engine (bore, stroke, rod, compression ratio).

    Returns
    -------
    float
        Net indicated mean effective pressure [Pa].
    """
    phi_deg = np.asarray(phi_deg, dtype=float)
    order = np.argsort(phi_deg)
    p, th = np.asarray(p, dtype=float)[order], phi_deg[order]
    step = np.median(np.diff(th))
    if th.size < 3 or not abs(th[-1] - th[0] + step - CYCLE_DEG) < 0.5 * step:
        raise VsensorError(f"cycle_imep needs one full {CYCLE_DEG:g} deg cycle on a uniform grid, got "
                           f"{th.size} samples over {th[-1] - th[0] if th.size else 0.0:g} deg")
    vol = cylinder_volume(np.deg2rad(own_angle_deg(th, 0.0)), spec)
    dv = np.roll(vol, -1) - vol
    work_seg = 0.5 * (p + np.roll(p, -1)) * dv
    return np.sum(work_seg) / spec.displacement_per_cylinder


def model_pressures(theta_deg, spec: EngineSpec, p_intake: float, p_exhaust: float,
                    imep_target: float | None = None, model: PressureModel = PressureModel()):
    """Transducer-free pressures of every cylinder on the engine grid ``theta_deg`` [deg].

    With ``imep_target`` [Pa] the combustion amplitude is solved (linear) so that the
    cylinder's net IMEP equals it; ``None`` gives motored traces.

    Parameters
    ----------
    theta_deg : ndarray, shape (N,)
        Engine crank angle [deg] (0 = cylinder 1 at its firing TDC).
    spec : EngineSpec
        The engine (geometry and firing TDC angles).
    p_intake : float
        Intake-manifold pressure [Pa].
    p_exhaust : float
        Exhaust-manifold pressure [Pa].
    imep_target : float, optional
        Net IMEP [Pa] every cylinder delivers (e.g. :func:`torque_balance_imep`); default
        None: motored traces.
    model : PressureModel
        The single-zone model (default its assumed parameters).

    Returns
    -------
    pressures : ndarray, shape (n_cyl, N)
        Every cylinder's pressure [Pa] on ``theta_deg``.
    amplitude : float
        The combustion amplitude [Pa] used (0 when motored; never negative).
    """
    th = np.asarray(theta_deg, dtype=float)
    ref_phi = np.linspace(-360.0, 360.0, 1440, endpoint=False)
    amp = 0.0
    if imep_target is not None:
        base, shape = model.parts(np.deg2rad(ref_phi), spec, p_intake, p_exhaust)
        i_base = cycle_imep(base, ref_phi, spec)
        i_shape = cycle_imep(shape, ref_phi, spec)
        amp = max((imep_target - i_base) / i_shape, 0.0)
    theta_i = np.deg2rad(th)[None, :] - spec.tdc_rad[:, None]
    return model.pressure(theta_i, spec, p_intake, p_exhaust, amp), amp


def shifted_pressures(p_ref_cycle, grid_deg, spec: EngineSpec, reference_cylinder: int):
    """Every cylinder's pressure from one cylinder's cycle trace, shifted by the TDC
    differences: p_i(θ) = p_ref(θ − θ_TDC,i + θ_TDC,ref).

    Parameters
    ----------
    p_ref_cycle : ndarray, shape (N,)
        The reference cylinder's pressure [Pa] over one cycle on ``grid_deg``.
    grid_deg : ndarray, shape (N,)
        Engine crank-angle grid [deg] over one 0–720° cycle (periodic).
    spec : EngineSpec
        The engine: firing TDC angles [deg].
    reference_cylinder : int
        The cylinder (1-based) ``p_ref_cycle`` belongs to.

    Returns
    -------
    ndarray, shape (n_cyl, N)
        Every cylinder's pressure [Pa] on ``grid_deg``.
    """
    g = np.asarray(grid_deg, dtype=float)
    p = np.asarray(p_ref_cycle, dtype=float)
    tdc_ref = spec.tdc_deg[reference_cylinder - 1]
    out = np.empty((spec.n_cyl, g.size))
    for i, tdc in enumerate(spec.tdc_deg):
        out[i] = np.interp(reference_angle_deg(g, tdc, tdc_ref), g, p, period=CYCLE_DEG)
    return out

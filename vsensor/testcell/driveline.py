"""Nonlinear torsional simulation of the test cell's driveline (thesis §2.2, §2.4, ch. 4).

The true engine is NOT the estimators' nine-node chain of Fig. 2.6: it is the finer network
of :func:`~vsensor.testcell.parts.true_shaft` (21 nodes: viscous-damper ring, damper hub,
nose, seven main journals and six crank pins joined by crank webs, rear flange with the
crank gear, flywheel, and a rear timing-gear train — idler, camshaft, pump drive — on mesh
stiffnesses), followed by the test cell's coupling flange and dynamometer rotor
(:class:`~vsensor.testcell.parts.TestCellParameters`). Elements are Kelvin–Voigt
(spring ∥ damper) or, for the silicone-fluid damper, a generalised Maxwell element
(branches of spring-in-series-with-dashpot: zero static stiffness, frequency-dependent
stiffness and damping; one internal state, the branch torque, per branch).

Every crank pin obeys the full Lagrangian equation of its own crank-slider (Eq. 2.13
written per throw)::

    J_i(ψ_i) θ̈_i + ½ J_i'(ψ_i) θ̇_i² = T_gas,i(ψ_i) − T_loss,i + (elastic torques)
    J_i(ψ) = J_rot,i + m_osc (ds/dψ)²,   ½ J_i'(ψ) = m_osc ds/dψ · d²s/dψ²

at the pin's *own* twisted angle ψ_i = θ_i − θ_TDC,i, with T_gas,i of Eq. (2.1). The
losses are those of :mod:`~vsensor.testcell.losses` (not the estimators' MEP formula): main
bearings on the main journals, big-end bearings and the piston group (skirt, ring tension,
gas-loaded rings) on the pins, seals on the nose and flange, the valve train on the
camshaft node. Auxiliaries: the belt side and fan at the damper hub; oil pump at the crank
gear; camshaft mean and pulsation (3rd and 6th crank order) at the camshaft node; fuel
pump, air compressor and hydraulic pump (with the fuel-pump and compressor pulsations) at
the pump drive. The dyno holds the speed with a PI controller on its own measured speed.

Solution method (assumed, documented): the working point is stationary, so the record
(warm-up + recorded cycles) is solved as a *periodic steady state* of the nonlinear
equations. The linear part (mean inertias, springs, dampers, Maxwell branches, PI
controller) is solved exactly in the frequency domain through its eigen-decomposition; the
nonlinear part (gas torque at each pin's own angle, the angle-dependent inertia and θ̇²
mass torque, speed-, angle- and pressure-dependent losses, pulsating auxiliaries) is moved
to the right-hand side and iterated to a fixed point (a harmonic-balance /
waveform-relaxation scheme). Two devices make the iteration contract:

* a chord-Newton term: the time-mean derivative κ_i of each node's nonlinear torque with
  respect to its absolute angle is moved into the linear operator;
* under-relaxation (factor 0.5) above 900 Hz, where the lightly damped local modes (crank
  pins, gear train, kHz range) are coupled parametrically through J(ψ).

It stops when the largest angle change is below 1e-7 rad, or when it stalls below 1e-6 rad
(far below the encoder's pitch errors, ~1e-4 rad); the achieved residual is stored in the
truth file. Node angles: the flywheel's from its speed, every node joined to it by springs
from the twist states; the damper ring (joined by fluid only) from its own speed, with its
arbitrary mean offset to the hub set to zero. The mean speed equals the setpoint exactly
(integral action).

Units: SI (rad, rad/s, N m, kg m², s); degrees only in names ``..._deg``. Gear-train nodes
are referred to the crank (angles in crank radians, inertias × ratio²).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from vsensor.errors import VsensorError
from vsensor.models.kinematics import piston_acceleration, piston_velocity
from vsensor.models.torques import auxiliary_torques
from vsensor.spec import EngineSpec, dc13
from vsensor.testcell import losses as _losses
from vsensor.testcell.parts import ShaftElement, TestCellParameters, TrueShaft, true_losses, true_shaft

__all__ = ["Driveline", "DrivelineResult", "node_names", "simulate_driveline"]


def node_names(spec: EngineSpec, shaft: TrueShaft | None = None) -> tuple[str, ...]:
    """Names of the test-cell nodes: the true shaft's nodes, then ``coupling`` and ``dyno``.

    ``spec`` the NOMINAL engine (the true shaft is built from it) unless ``shaft`` is given.
    """
    shaft = true_shaft(spec) if shaft is None else shaft
    return tuple(shaft.names) + ("coupling", "dyno")


@dataclass
class DrivelineResult:
    """Converged periodic solution on the uniform simulation time grid.

    ``t`` (T,) [s] from the start of the warm-up; ``theta``, ``omega``, ``alpha``
    (n_nodes, T) [rad, rad/s, rad/s²] of every node; ``gas_torque`` (n_cyl, T) [N m] of
    each pin; ``torques`` dict of (…, T) arrays (losses, auxiliary, brake) [N m];
    ``iterations`` and ``residual`` [rad] of the fixed point; ``info`` holds the oil
    temperature and the Maxwell branch torques.
    """

    t: np.ndarray
    theta: np.ndarray
    omega: np.ndarray
    alpha: np.ndarray
    gas_torque: np.ndarray
    torques: dict
    iterations: int
    residual: float
    omega_ref: float
    dt: float
    info: dict = field(default_factory=dict)


class Driveline:
    """The test cell's nonlinear driveline for one true engine and test cell.

    ``spec`` is the TRUE engine (:func:`~vsensor.testcell.truth.true_engine`: geometry,
    masses, auxiliaries), ``cell`` the test-cell parameters, ``shaft`` the true shaft
    (default :func:`~vsensor.testcell.parts.true_shaft` of the nominal DC13-class spec the
    true engine was made from: pass it when simulating another nominal engine), ``loss``
    the true loss constants. Call :meth:`solve`.
    """

    def __init__(self, spec: EngineSpec, cell: TestCellParameters, shaft: TrueShaft | None = None,
                 loss=None):
        self.spec = spec
        self.cell = cell
        self.shaft = true_shaft(dc13()) if shaft is None else shaft
        self.loss = true_losses() if loss is None else loss
        sh = self.shaft
        n_cyl = spec.n_cyl
        if len(sh.pins) != spec.n_throws:
            raise VsensorError(f"driveline: the true shaft has {len(sh.pins)} crank pins, the engine {spec.n_throws} "
                               "crank throws")
        self.n_cyl = n_cyl
        self.n_engine = len(sh.names)
        self.names = tuple(sh.names) + ("coupling", "dyno")
        self.n = n = self.n_engine + 2
        psi = np.linspace(0.0, 2 * np.pi, 4096, endpoint=False)
        self.j_osc_mean = float(spec.m_osc * np.mean(piston_velocity(psi, spec) ** 2))
        self.i_pin = np.asarray(sh.pins, int)[spec.throw_index]  # each cylinder's crank pin (shared on a V)
        self._shared_pins = len(set(self.i_pin.tolist())) < n_cyl
        self.i_main = np.asarray(sh.mains, int)
        self.i_fly = sh.flywheel
        self.i_coupling = self.n_engine
        self.i_dyno = self.n_engine + 1
        J = np.zeros(n)
        J[: self.n_engine] = sh.inertia
        self._add_at_pins(J, self.j_osc_mean)
        J[self.i_coupling] = cell.coupling_inertia
        J[self.i_dyno] = cell.dyno_inertia
        self.J = J
        self.c_abs = np.zeros(n)
        self.c_abs[: self.n_engine] = sh.absolute_damping
        self.c_abs[self.i_dyno] = cell.dyno_bearing_damping
        els = list(sh.elements) + [
            ShaftElement("coupling", self.i_fly, self.i_coupling, "coupling", cell.coupling_stiffness,
                         cell.coupling_damping),
            ShaftElement("cardan shaft", self.i_coupling, self.i_dyno, "coupling", cell.shaft_stiffness,
                         cell.shaft_damping)]
        self.elements = els
        self.springs = [e for e in els if not e.maxwell]
        self.maxwells = [e for e in els if e.maxwell]
        self.n_spring = len(self.springs)
        self.branches = [(e.a, e.b, k, c) for e in self.maxwells for (k, c) in e.maxwell]
        self.n_branch = len(self.branches)
        self.i_coupling_spring = next(i for i, e in enumerate(self.springs) if e.name == "coupling")
        self._paths()
        self._build_state_space()

    # ------------------------------------------------------------------ topology
    def _paths(self) -> None:
        """P (n, n_spring): θ_i − θ_fly = P[i] · δ over the spring tree; nodes reached only
        through Maxwell elements (the damper ring) are ``floating`` with an anchor node."""
        n = self.n
        P = np.zeros((n, self.n_spring))
        seen = {self.i_fly}
        stack = [self.i_fly]
        while stack:
            u = stack.pop()
            for k, e in enumerate(self.springs):
                for v, sgn in ((e.b, 1.0), (e.a, -1.0)):
                    other = e.a if v == e.b else e.b
                    if other == u and v not in seen:
                        P[v] = P[u]
                        P[v, k] += sgn
                        seen.add(v)
                        stack.append(v)
        self.P = P
        self.floating = {}
        for e in self.maxwells:
            for v, other in ((e.b, e.a), (e.a, e.b)):
                if v not in seen and other in seen:
                    self.floating[v] = other
        if len(seen) + len(self.floating) != n:
            raise VsensorError("driveline: the true shaft network is not connected")

    # ------------------------------------------------------------------ linear part
    def _build_state_space(self) -> None:
        """State x = [ω (n), δ (n_spring) with δ_e = θ_b − θ_a, τ (Maxwell branches), z = ∫(ω_dyno − ω_ref)].

        Inputs u = [F (n) external/nonlinear node torques [N m], ω_ref [rad/s]].
        """
        n, J, ca = self.n, self.J, self.c_abs
        ns_, nb = self.n_spring, self.n_branch
        ns = n + ns_ + nb + 1
        A = np.zeros((ns, ns))
        B = np.zeros((ns, n + 1))
        for i in range(n):
            A[i, i] -= ca[i] / J[i]
            B[i, i] = 1.0 / J[i]
            if i < self.n_engine:
                # The engine's absolute (oil-film) dampers act on the speed deviation from
                # the mean, ω_i − ω_ref: the mean bearing losses are in the loss models.
                B[i, n] += ca[i] / J[i]
        for k, e in enumerate(self.springs):
            a, b, d = e.a, e.b, n + k
            A[a, d] += e.stiffness / J[a]
            A[b, d] -= e.stiffness / J[b]
            A[a, a] -= e.damping / J[a]
            A[a, b] += e.damping / J[a]
            A[b, b] -= e.damping / J[b]
            A[b, a] += e.damping / J[b]
            A[d, b] += 1.0
            A[d, a] -= 1.0
        for j, (a, b, kj, cj) in enumerate(self.branches):
            q = n + ns_ + j
            # branch torque τ (on a: +τ, on b: −τ); dτ/dt = k (ω_b − ω_a) − (k/c) τ
            A[a, q] += 1.0 / J[a]
            A[b, q] -= 1.0 / J[b]
            A[q, b] += kj
            A[q, a] -= kj
            A[q, q] -= kj / cj
        idy, iz = self.i_dyno, ns - 1
        A[idy, idy] -= self.cell.kp / J[idy]
        A[idy, iz] -= self.cell.ki / J[idy]
        B[idy, n] = self.cell.kp / J[idy]
        A[iz, idy] = 1.0
        B[iz, n] = -1.0
        self.A, self.B = A, B
        self.n_states = ns
        # absolute angle deviation y_i = θ_i − ω_ref t − const = z + (P_i − P_dyno) δ
        R = np.zeros((n, ns))
        for i in range(n):
            if i in self.floating:
                continue  # no angle-dependent torque acts on the damper ring (κ = 0)
            R[i, iz] = 1.0
            R[i, n:n + ns_] = self.P[i] - self.P[idy]
        self.R = R
        self._set_kappa(np.zeros(n))

    def _set_kappa(self, kappa: np.ndarray) -> None:
        """Eigen-decompose A + diag(κ/J) R: the chord-Newton preconditioner of :meth:`solve`."""
        n = self.n
        self.kappa = np.asarray(kappa, float).copy()
        Ak = self.A.copy()
        Ak[:n] += (self.kappa / self.J)[:, None] * self.R
        lam, V = np.linalg.eig(Ak)
        self.lam = lam
        self.V = V
        self.Vinv = np.linalg.inv(V)
        self.G = self.Vinv @ self.B.astype(complex)
        self.G_F = np.ascontiguousarray(self.G[:, :n])

    def modes_hz(self) -> np.ndarray:
        """Damped natural frequencies [Hz] of the linear (mean-inertia) test-cell network, ascending."""
        f = np.abs(self.lam.imag) / (2 * np.pi)
        f = np.unique(np.round(f[self.lam.imag > 1e-9], 6))
        return np.sort(f)

    def engine_eigen(self):
        """Eigenvalues [1/s] of the free engine alone (true shaft, no coupling or dyno)."""
        m = self.n_engine
        keep = [i for i, e in enumerate(self.springs) if e.a < m and e.b < m]
        nb = self.n_branch
        idx = (list(range(m)) + [self.n + k for k in keep]
               + [self.n + self.n_spring + j for j in range(nb)])
        A = self.A[np.ix_(idx, idx)].copy()
        # remove the absolute dampers' DC reference (irrelevant for the modes) — already in A
        return np.linalg.eigvals(A)

    def engine_modes_hz(self) -> np.ndarray:
        """Damped natural frequencies [Hz] of the free engine (true shaft, Maxwell damper
        included): ``[0.0 (rigid body), first elastic, …]`` ascending."""
        lam = self.engine_eigen()
        f = np.abs(lam.imag[lam.imag > 1e-6]) / (2 * np.pi)
        return np.concatenate([[0.0], np.sort(np.unique(np.round(f, 6)))])

    def engine_damping_ratios(self) -> np.ndarray:
        """Modal damping ratios [-] of :meth:`engine_modes_hz` (rigid body: 0)."""
        lam = self.engine_eigen()
        lam = lam[lam.imag > 1e-6]
        order = np.argsort(lam.imag)
        z = -lam.real[order] / np.abs(lam[order])
        return np.concatenate([[0.0], z])

    def _linear_solve(self, F_hat: np.ndarray, omega_ref: float, n_t: int, s: np.ndarray):
        """Frequency-domain response (all states, rfft bins) of the linear network to node
        torques F (rfft, (n, nf)) and the speed reference."""
        n = self.n
        Q = self.G_F @ F_hat
        Q[:, 0] += self.G[:, n] * (omega_ref * n_t)
        key = (s.size, s[-1], tuple(self.lam))
        if getattr(self, "_inv_key", None) != key:
            self._inv = 1.0 / (s[None, :] - self.lam[:, None])
            self._inv_key = key
        Q *= self._inv
        return self.V @ Q

    # ------------------------------------------------------------------ torques
    def forcing(self, theta, omega, alpha, pressure_fn, oil_degC, rpm_ref, want_parts=False):
        """Right-hand-side node torques F (n, T) [N m] of the nonlinear terms and external loads.

        ``theta``, ``omega``, ``alpha`` (n, T) the current iterate; ``pressure_fn(c, psi_rad)``
        returns cylinder c's pressure [Pa] at own angle psi; ``oil_degC`` (T,) oil temperature.
        """
        spec, sh, lp = self.spec, self.shaft, self.loss
        n_cyl, n = self.n_cyl, self.n
        T = theta.shape[1]
        F = np.zeros((n, T))
        to_rpm = 60.0 / (2 * np.pi)
        ip = self.i_pin
        psi = theta[ip] - spec.tdc_rad[:, None]
        ds, d2s = self._slider(psi)
        p = np.empty_like(psi)
        for cyl in range(n_cyl):
            p[cyl] = pressure_fn(cyl, psi[cyl])
        tgas = (p - spec.crankcase_pressure) * (spec.piston_area * ds)  # Eq. (2.1)
        w_pin = omega[ip]
        m_osc = spec.m_osc
        f_nl = -(m_osc * ds * ds - self.j_osc_mean) * alpha[ip] - (m_osc * ds * d2s) * (w_pin * w_pin)
        losses = self._losses(theta, omega, psi, ds, p, oil_degC, parts=want_parts)
        loss_total = losses["total"]
        self._add_at_pins(F, tgas + f_nl)
        F -= loss_total
        aux = self._auxiliaries(theta, omega, oil_degC)
        F -= aux["total"]
        F[self.i_dyno] -= self._t_ff
        parts = {}
        if want_parts:
            parts = {"gas": tgas, "losses": loss_total, "auxiliary": aux["total"],
                     "aux_pulsation": aux["pulsation"]}
            for k, v in losses.items():
                if k != "total":
                    parts["loss_" + k] = v
        return F, tgas, parts

    def _losses(self, theta, omega, psi, ds, p, oil_degC, parts=False):
        """Loss torques (n, T) [N m, resisting] of :mod:`~vsensor.testcell.losses` at every node."""
        spec, sh, lp = self.spec, self.shaft, self.loss
        n, T = theta.shape
        out = np.zeros((n, T))
        im, ip = self.i_main, self.i_pin
        main = _losses.bearing_friction(omega[im], oil_degC, lp)
        out[im] += main
        lam = spec.crank_radius / spec.conrod_length
        big = lp.big_end * lp.mu_ratio(oil_degC, lp.bearing_film_dT) * omega[ip] * self._big_end_factor(psi)
        pist = _losses.piston_friction(ds, omega[ip], p, oil_degC, spec.bore, spec.crankcase_pressure, lp,
                                       parts=parts)
        pist_total = (pist[0] + pist[1] + pist[2]) if parts else pist
        self._add_at_pins(out, big + pist_total)
        out[sh.nose] += lp.seal_front
        out[sh.crank_gear] += lp.seal_rear
        valve = _losses.valve_train_friction(theta[sh.camshaft], omega[sh.camshaft], oil_degC,
                                             spec.tdc_rad, lp)
        out[sh.camshaft] += valve
        res = {"total": out}
        if parts:
            res.update({"main_bearings": main, "big_ends": big, "skirt": pist[0], "ring_tension": pist[1],
                        "ring_gas": pist[2], "valve_train": valve,
                        "seals": np.full(T, lp.seal_front + lp.seal_rear)})
        return res

    def _add_at_pins(self, out, values) -> None:
        """Add per-cylinder values (n_cyl, …) to the rows of their crank pins in place (a V
        engine's two cylinders of a throw onto the same pin)."""
        if self._shared_pins:
            np.add.at(out, self.i_pin, values)
        else:
            out[self.i_pin] += values

    def _auxiliaries(self, theta, omega, oil_degC):
        """Auxiliary torques (n, T) [N m, resisting]: mean-value models at the node's speed
        plus the pulsations, at the nodes that drive them."""
        sh = self.shaft
        n, T = theta.shape
        to_rpm = 60.0 / (2 * np.pi)
        out = np.zeros((n, T))
        t_hub = auxiliary_torques(omega[sh.hub] * to_rpm, oil_degC, self.spec)
        out[sh.hub] = t_hub["alternator"] + t_hub["ac_compressor"] + t_hub["coolant_pump"] + t_hub["fan"]
        t_gear = auxiliary_torques(omega[sh.crank_gear] * to_rpm, oil_degC, self.spec)
        out[sh.crank_gear] = t_gear["oil_pump"]
        t_cam = auxiliary_torques(omega[sh.camshaft] * to_rpm, oil_degC, self.spec)
        cam_p, fp_p, air_p = self._pulsations(theta[sh.camshaft], theta[sh.pump_drive])
        out[sh.camshaft] = t_cam["camshaft"] + cam_p
        t_pump = auxiliary_torques(omega[sh.pump_drive] * to_rpm, oil_degC, self.spec)
        out[sh.pump_drive] = (t_pump["air_compressor"] + t_pump["fuel_pump"] + t_pump["hydraulic_pump"]
                              + fp_p + air_p)
        return {"total": out, "pulsation": cam_p + fp_p + air_p}

    _TABLE_N = 1 << 16  # points per revolution of the crank-slider tables

    def _slider_exact(self, psi):
        """ds/dψ [m/rad] and d²s/dψ² [m/rad²] of Eq. (2.3)–(2.4) from one sin/cos evaluation
        (the offset crank-slider of :mod:`vsensor.models.kinematics` with a pin offset)."""
        if self.spec.pin_offset:
            return piston_velocity(psi, self.spec), piston_acceleration(psi, self.spec)
        r = self.spec.crank_radius
        lam = r / self.spec.conrod_length
        sn = np.sin(psi)
        cs = np.cos(psi)
        s2 = sn * sn
        q = 1.0 - (lam * lam) * s2
        rq = np.sqrt(q)
        ds = r * sn * (1.0 + lam * cs / rq)  # Eq. (2.3)
        d2s = r * (cs + (lam * (cs * cs - s2) + lam**3 * s2 * s2) / (q * rq))  # Eq. (2.4)
        return ds, d2s

    def _big_end_factor(self, psi):
        """(1 + λ cos ψ / cos β)² of :func:`~vsensor.testcell.losses.big_end_friction`, tabulated."""
        if not hasattr(self, "_tab_be"):
            n = self._TABLE_N
            g = np.arange(n + 1) * (2 * np.pi / n)
            lam = self.spec.crank_radius / self.spec.conrod_length
            self._tab_be = (1.0 + lam * np.cos(g) / np.sqrt(1.0 - (lam * np.sin(g)) ** 2)) ** 2
        n = self._TABLE_N
        u = psi * (n / (2 * np.pi))
        i = np.floor(u)
        fr = u - i
        ii = i.astype(np.int64) & (n - 1)
        t = self._tab_be
        return t[ii] + fr * (t[ii + 1] - t[ii])

    def _slider(self, psi):
        """ds/dψ and d²s/dψ² (Eq. 2.3–2.4) by linear interpolation in 2^16-point tables per
        revolution (relative error ~1e-9, three times faster than the trigonometry)."""
        if not hasattr(self, "_tab"):
            n = self._TABLE_N
            g = np.arange(n + 1) * (2 * np.pi / n)
            self._tab = self._slider_exact(g)
        n = self._TABLE_N
        u = psi * (n / (2 * np.pi))
        i = np.floor(u)
        fr = u - i
        ii = i.astype(np.int64)
        ii &= n - 1
        t1, t2 = self._tab
        a = t1[ii]
        b = t2[ii]
        ii += 1
        ds = a + fr * (t1[ii] - a)
        d2s = b + fr * (t2[ii] - b)
        return ds, d2s

    def _pulsations(self, theta_cam, theta_pump):
        """Zero-mean pulsating torques [N m] of camshaft (at its node), fuel pump and air compressor
        (at the pump drive), assumed shapes; angles crank-referred [rad]."""
        a, cell = self.spec.auxiliaries, self.cell
        # camshaft: 6 pulses per cam revolution -> order 6*gr_camshaft = 3 of the crank
        order_cam = a.camshaft_pulses_per_cam_rev * a.gr_camshaft
        ph = math.radians(cell.camshaft_phase_deg)
        h2 = cell.camshaft_second_harmonic
        cam = a.camshaft_amplitude / (1 + h2) * (
            np.sin(order_cam * theta_cam + ph) + h2 * np.sin(2 * order_cam * theta_cam + 2 * ph + 0.6))
        # fuel pump: 4 pulses per revolution, half-sine pumping strokes, zero mean
        order_fp = a.fuel_pump_pulses_per_rev * a.gr_fuel_pump
        x = np.sin(order_fp * theta_pump + math.radians(a.fuel_pump_phase_deg))
        fp = a.fuel_pump_amplitude * (np.maximum(x, 0.0) - 1.0 / math.pi)
        # air compressor: two pistons, one stroke each per compressor revolution
        air = a.air_compressor_amplitude * np.sin(
            2.0 * a.gr_air * theta_pump + math.radians(cell.air_compressor_phase_deg))
        return cam, fp, air

    def mean_losses(self, rpm: float, oil_degC: float, pressure_cycle=None, parts: bool = False):
        """Mean loss and auxiliary torque [N m] at steady speed ``rpm`` (true models).

        ``pressure_cycle`` (callable ψ [rad] → p [Pa], own angle, −π·2…2π, one cylinder's
        mean cycle; default: the crankcase pressure, no gas loading) feeds the gas-loaded
        ring friction. Evaluated over one cycle at constant speed on a 0.25° grid. The
        oil-film dampers act on the speed deviation and add no mean torque. Returns
        ``(losses, auxiliary)``, or with ``parts`` a dict of the loss components too.
        """
        spec = self.spec
        w = rpm * 2 * np.pi / 60.0
        th = np.deg2rad(np.arange(0.0, 720.0, 0.25))
        T = th.size
        theta = np.tile(th, (self.n, 1))
        omega = np.full((self.n, T), w)
        oil = np.full(T, float(oil_degC))
        psi = theta[self.i_pin] - spec.tdc_rad[:, None]
        ds, _ = self._slider(psi)
        if pressure_cycle is None:
            p = np.full_like(psi, spec.crankcase_pressure)
        else:
            own = np.mod(psi + 2 * np.pi, 4 * np.pi) - 2 * np.pi
            p = pressure_cycle(own)
        lo = self._losses(theta, omega, psi, ds, p, oil, parts=True)
        aux = self._auxiliaries(theta, omega, oil)
        fric = float(np.sum(lo["total"].mean(axis=1)))
        aux_m = float(np.sum(aux["total"].mean(axis=1)))
        if parts:
            comp = {k: float(np.sum(np.atleast_2d(v).mean(axis=-1))) for k, v in lo.items() if k != "total"}
            return fric, aux_m, comp
        return fric, aux_m

    def _angles(self, W, D, base, n_t, s_inv):
        """Node angles (n, T) from the speeds W and twists D (rfft bins): the flywheel's by
        integrating its speed, the spring-joined nodes through the twists, the floating
        damper ring by integrating its speed (mean offset to its anchor set to zero)."""
        phi = np.fft.irfft(W[self.i_fly] * s_inv, n_t)
        theta_fly = base + phi - phi[0]
        delta = np.fft.irfft(D, n_t, axis=1)
        theta = theta_fly[None, :] + self.P @ delta
        for v, anchor in self.floating.items():
            pv = np.fft.irfft(W[v] * s_inv, n_t)
            th = base + pv
            theta[v] = th - np.mean(th - theta[anchor])
        return theta

    # ------------------------------------------------------------------ solve
    def solve(self, rpm: float, pressure_fn, n_total_cycles: int, oil_fn, t_ff: float,
              tol: float = 1e-7, max_iter: int = 40, stall_tol: float = 1e-6, theta_start_deg: float = 0.0,
              verbose: bool = False, relax_above_hz: float = 900.0,
              relax_factor: float = 0.5, fail_tol: float = 1e-5) -> DrivelineResult:
        """Periodic steady state over ``n_total_cycles`` engine cycles at speed setpoint ``rpm``.

        ``pressure_fn(c, psi_rad)`` cylinder pressure [Pa] of cylinder index c at its own
        (unwrapped) angle; ``oil_fn(t)`` oil temperature [°C] at time t [s]; ``t_ff``
        [N m] the dyno's feed-forward torque; the flywheel angle at t = 0 is
        ``theta_start_deg``. Iterates to max |Δθ| < ``tol`` [rad] (or a stall below
        ``stall_tol``); raises :class:`~vsensor.errors.VsensorError` if the last change is
        still above ``fail_tol`` [rad] after ``max_iter`` iterations.
        """
        cell = self.cell
        self._t_ff = float(t_ff)
        w_ref = rpm * 2 * np.pi / 60.0
        steps_per_cycle = int(round(720.0 / cell.step_deg))
        n_t = steps_per_cycle * n_total_cycles
        t_cycle = 4 * np.pi / w_ref
        dt = t_cycle / steps_per_cycle
        t = np.arange(n_t) * dt
        oil = oil_fn(t)
        f = np.fft.rfftfreq(n_t, dt)
        s = 2j * np.pi * f
        s_inv = np.zeros_like(s)
        s_inv[1:] = 1.0 / s[1:]
        n, nf, i_fly = self.n, self.n_engine, self.i_fly
        th0 = math.radians(theta_start_deg)
        # initial iterate: rigid rotation at the setpoint speed
        base = th0 + w_ref * t
        theta = np.repeat(base[None, :], n, axis=0)
        omega = np.full((n, n_t), w_ref)
        alpha = np.zeros((n, n_t))
        residual = np.inf
        best, since_best = np.inf, 0
        it = 0
        X_prev = np.zeros((self.n_states, s.size), complex)
        kappa = np.zeros(n)
        self._set_kappa(kappa)
        eps = 1e-4  # rad, finite-difference step of the preconditioner
        relax = np.where(f > relax_above_hz, relax_factor, 1.0)
        for it in range(1, max_iter + 1):
            F, _, _ = self.forcing(theta, omega, alpha, pressure_fn, oil, rpm)
            if 2 <= it <= 4:
                F2, _, _ = self.forcing(theta + eps, omega, alpha, pressure_fn, oil, rpm)
                kappa = np.mean(F2 - F, axis=1) / eps
                self._set_kappa(kappa)
            F_hat = np.fft.rfft(F, axis=1) - self.kappa[:, None] * (self.R @ X_prev)
            X = self._linear_solve(F_hat, w_ref, n_t, s)
            if it > 1:
                # under-relax the lightly damped throw modes (parametric J(ψ) coupling)
                X = X_prev + relax[None, :] * (X - X_prev)
            X_prev = X
            W = X[:n]
            D = X[n:n + self.n_spring]
            omega_new = np.fft.irfft(W, n_t, axis=1)
            alpha_new = np.fft.irfft(W * s[None, :], n_t, axis=1)
            theta_new = self._angles(W, D, base, n_t, s_inv)
            residual = float(np.max(np.abs(theta_new - theta)))
            if verbose:
                print(f"iteration {it}: max |dtheta| = {residual:.3e} rad, kappa = {np.round(kappa, 1)}")
            theta, omega, alpha = theta_new, omega_new, alpha_new
            if residual < tol:
                break
            # stalled: the lightly damped throw modes (~1.6 kHz) contract only slowly; the
            # remaining change is far below the encoder pitch errors (~1e-4 rad)
            if residual < 0.8 * best:
                best, since_best = residual, 0
            else:
                since_best += 1
                if since_best >= 4 and residual < stall_tol:
                    break
        if not residual < fail_tol:
            raise VsensorError(
                f"driveline: the periodic solution at {rpm:g} RPM did not converge "
                f"(max angle change {residual:.2e} rad after {it} iterations, limit {fail_tol:g} rad)")
        F, tgas, parts = self.forcing(theta, omega, alpha, pressure_fn, oil, rpm, want_parts=True)
        cp = self.springs[self.i_coupling_spring]
        # torque the rubber coupling takes off the flywheel (positive = engine drives dyno)
        brake = -(cp.stiffness * (theta[cp.b] - theta[cp.a]) + cp.damping * (omega[cp.b] - omega[cp.a]))
        parts["brake"] = brake
        idy = self.i_dyno
        sh_el = self.springs[self.i_coupling_spring + 1]
        # dyno torque from the dyno node's balance: J ω̇ = shaft torque − c ω + T_dyno
        shaft = sh_el.stiffness * (theta[sh_el.a] - theta[idy]) + sh_el.damping * (omega[sh_el.a] - omega[idy])
        parts["dyno"] = shaft - self.c_abs[idy] * omega[idy] - self.J[idy] * alpha[idy]
        res = DrivelineResult(t=t, theta=theta, omega=omega, alpha=alpha, gas_torque=tgas,
                              torques=parts, iterations=it, residual=residual, omega_ref=w_ref, dt=dt)
        res.info["oil_degC"] = oil
        nb0 = n + self.n_spring
        res.info["maxwell_torque"] = np.fft.irfft(X_prev[nb0:nb0 + self.n_branch], n_t, axis=1)
        return res

    # ------------------------------------------------------------------ energy
    def energy(self, res: DrivelineResult, i0: int, i1: int) -> dict:
        """Work [J] of every torque group between samples ``i0`` and ``i1`` (trapezoid in time).

        ``gas`` indicated (Σ T_gas,i θ̇_i), ``brake`` (coupling torque × flywheel speed),
        ``friction`` (all true losses + oil-film dampers), ``auxiliary``, ``relative_damping``
        (engine dampers, shaft sections, gear meshes and the damper fluid's dashpots τ²/c),
        ``kinetic`` the change of kinetic energy of the engine nodes (with the
        angle-dependent pin inertia) and ``potential`` of the engine springs and the
        damper fluid's elastic parts (τ²/2k).
        """
        sl = slice(i0, i1 + 1)
        dt = res.dt
        w = res.omega[:, sl]
        P = res.torques
        nf, ip = self.n_engine, self.i_pin

        def integ(x):
            return float(np.trapezoid(x, dx=dt))

        gas = integ(np.sum(P["gas"][:, sl] * w[ip], axis=0))
        brake = integ(P["brake"][sl] * w[self.i_fly])
        fr = integ(np.sum(P["losses"][:nf, sl] * w[:nf], axis=0))
        fr += integ(np.sum(self.c_abs[:nf, None] * (w[:nf] - res.omega_ref) * w[:nf], axis=0))
        aux = integ(np.sum(P["auxiliary"][:nf, sl] * w[:nf], axis=0))
        eng = [e for e in self.springs if e.a < nf and e.b < nf]
        rel = integ(sum(e.damping * (w[e.b] - w[e.a]) ** 2 for e in eng))
        tau = res.info["maxwell_torque"]
        rel += integ(sum(tau[j, sl] ** 2 / c for j, (_, _, _, c) in enumerate(self.branches)))

        def ke(j):
            e = 0.0
            for i in range(nf):
                Ji = self.J[i]
                for c in np.nonzero(ip == i)[0]:  # the cylinders on this pin
                    ds = piston_velocity(res.theta[i, j] - self.spec.tdc_rad[c], self.spec)
                    Ji = Ji - self.j_osc_mean + self.spec.m_osc * ds**2
                e += 0.5 * Ji * res.omega[i, j] ** 2
            return e

        def pe(j):
            e = sum(0.5 * el.stiffness * (res.theta[el.b, j] - res.theta[el.a, j]) ** 2 for el in eng)
            e += sum(0.5 * tau[q, j] ** 2 / k for q, (_, _, k, _) in enumerate(self.branches))
            return float(e)

        return {
            "gas": gas, "brake": brake, "friction": fr, "auxiliary": aux,
            "relative_damping": rel, "kinetic": ke(i1) - ke(i0), "potential": pe(i1) - pe(i0),
        }


def simulate_driveline(spec: EngineSpec, cell: TestCellParameters, rpm: float, pressure_fn,
                       n_total_cycles: int, oil_fn, t_ff: float, **kw) -> tuple[Driveline, DrivelineResult]:
    """Build the :class:`Driveline` for the TRUE ``spec`` and solve one working point."""
    d = Driveline(spec, cell, shaft=kw.pop("shaft", None))
    return d, d.solve(rpm, pressure_fn, n_total_cycles, oil_fn, t_ff, **kw)

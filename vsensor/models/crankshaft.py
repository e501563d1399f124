"""Crankshaft models: the 9-DOF lumped torsional model (thesis §2.4–2.5, Eq. 2.20–2.30).

The crankshaft is a chain of ``n_throws + 3`` rigid nodes (Fig. 2.6): damper wheel, front end,
one node per crank throw (throw 1 nearest the front), flywheel. An inline engine has one
cylinder per throw (``n_throws = n_cyl``); a V engine's throw carries the summed torques of
its two cylinders (:attr:`vsensor.spec.EngineSpec.throw_index`). Per-cylinder results
(inputs and throw responses) keep one row per cylinder: a cylinder's row is its throw's. Neighbouring nodes are
joined by *relative* elements (spring ``spec.stiffness[k]`` [N m/rad] parallel to a damper
``spec.relative_damping[k]`` [N m s/rad] between node ``k`` and ``k+1``, 0-based); every node
may have an *absolute* damper ``spec.absolute_damping[k]`` [N m s/rad] to the engine block
(bearing losses). With the constant-inertia-and-speed simplification (Eq. 2.15, 2.20) the
model is linear time-invariant::

    J θ̈ + C θ̇ + K θ = T                                  Eq. (2.26)

where ``T`` (n_nodes,) are the external torques *on* the nodes [N m], signed so that a
positive torque accelerates the node (pass friction, load and auxiliary torques, which
the thesis and :mod:`vsensor.models.torques` write as positive resisting magnitudes, with a minus
sign). Angles in rad, speeds in rad/s, time in s, frequencies in Hz at the edges.

Two-neighbour form. The thesis prints Eq. (2.23)–(2.25) with the element towards node
``i+1`` only; a node in the middle of a chain is pulled by both neighbours. Implemented is
the correct form::

    J_i θ̈_i = C_{i+1,i}(θ̇_{i+1} − θ̇_i) − C_{i,i−1}(θ̇_i − θ̇_{i−1}) − C_i θ̇_i
              + K_{i+1,i}(θ_{i+1} − θ_i) − K_{i,i−1}(θ_i − θ_{i−1}) + T_i

(terms with a neighbour that does not exist are absent), which gives the symmetric
tridiagonal ``K`` and ``C`` the thesis describes below Eq. (2.26).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vsensor.errors import VsensorError
from vsensor.models.torques import inertia, inertia_derivative_factor
from vsensor.spec import EngineSpec

__all__ = [
    "chain_elements",
    "torsional_matrices",
    "total_inertia",
    "input_names",
    "output_names",
    "state_names",
    "assemble_inputs",
    "Simulation",
    "Modes",
    "DampedMode",
    "TorsionalModel",
    "rigid_body_frequency_response",
    "rigid_body_free_motion",
]


def _control():
    """python-control, imported on the first call (it loads matplotlib and scipy.optimize,
    about a second of CPU that only :meth:`TorsionalModel.state_space` needs)."""
    import control

    return control


# ----------------------------------------------------------------------------- matrices
def _chain_matrix(element_values, n_nodes: int) -> np.ndarray:
    """Symmetric tridiagonal matrix of relative elements between node k and k+1."""
    m = np.zeros((n_nodes, n_nodes))
    for k, v in enumerate(element_values):
        m[k, k] += v
        m[k + 1, k + 1] += v
        m[k, k + 1] -= v
        m[k + 1, k] -= v
    return m


def chain_elements(spec: EngineSpec, with_load: bool = False) -> dict:
    """Element and node values of the lumped chain, front to back.

    Without the load side the n = n_throws + 3 nodes of Fig. 2.6; with ``with_load=True``
    (needs ``spec.load``) two more behind the flywheel: the coupling flange and the
    dynamometer, whose PI speed controller is an absolute damper ``dyno_damping + kp`` and a
    spring ``ki`` to ground (``k_ground``).

    Parameters
    ----------
    spec : EngineSpec
        The engine: node inertias [kg m²], relative springs [N m/rad] and dampers
        [N m s/rad], absolute dampers [N m s/rad], and the load side ``spec.load``.
    with_load : bool
        Append the load side's coupling and dynamometer nodes.

    Returns
    -------
    dict
        ``"J"`` (n,) node inertias [kg m²]; ``"k"`` (n−1,) relative springs [N m/rad];
        ``"c"`` (n−1,) relative dampers [N m s/rad] (element k between node k and k+1,
        0-based); ``"c_abs"`` (n,) absolute dampers to the block [N m s/rad];
        ``"k_ground"`` the controller's spring to ground [N m/rad] (0 without the load
        side); ``"names"`` the n node names.

    Raises
    ------
    vsensor.errors.VsensorError
        ``with_load=True`` but ``spec.load`` is None.
    """
    J = list(np.asarray(spec.node_inertias, dtype=float))
    k = list(map(float, spec.stiffness))
    c = list(map(float, spec.relative_damping))
    c_abs = list(map(float, spec.absolute_damping))
    names = tuple(spec.node_names)
    k_ground = 0.0
    if with_load:
        ls = spec.load
        if ls is None:
            raise VsensorError("with_load=True but the engine description has no load side (spec.load is None)")
        J += [ls.coupling_inertia, ls.dyno_inertia]
        k += [ls.coupling_stiffness, ls.shaft_stiffness]
        c += [ls.coupling_damping, ls.shaft_damping]
        c_abs += [0.0, ls.dyno_damping + ls.kp]
        names += ("coupling", "dyno")
        k_ground = float(ls.ki)
    return {"J": np.array(J), "k": np.array(k), "c": np.array(c), "c_abs": np.array(c_abs),
            "k_ground": k_ground, "names": names}


def torsional_matrices(spec: EngineSpec, with_load: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Inertia, damping and stiffness matrices ``(J, C, K)`` of Eq. (2.26), each (n, n).

    n = ``n_throws + 3`` nodes (9 for the inline six, Fig. 2.6), front to back; with
    ``with_load=True`` the two load-side nodes of ``spec.load`` follow the flywheel
    (:func:`chain_elements`; the controller's integral gain adds ``ki`` to K's last
    diagonal entry).

    * ``J`` [kg m²] diagonal: :attr:`vsensor.spec.EngineSpec.node_inertias` (throws from Eq. 2.20).
    * ``K`` [N m/rad] symmetric tridiagonal from the relative springs ``spec.stiffness``
      (element k between node k and k+1); without the load side singular, its null vector
      is ``ones(n)`` (a rigid rotation stores no energy).
    * ``C`` [N m s/rad] = tridiagonal relative dampers ``spec.relative_damping`` (same
      pattern as ``K``) + ``diag(spec.absolute_damping)`` (bearings to the block).

    Two-neighbour form of Eq. (2.23)–(2.25); see the module docstring.

    Parameters
    ----------
    spec : EngineSpec
        The engine: node inertias [kg m²], relative springs [N m/rad] and dampers
        [N m s/rad], absolute dampers [N m s/rad], and the load side ``spec.load``.
    with_load : bool
        Include the load side's two nodes (coupling and dynamometer).

    Returns
    -------
    J : ndarray, shape (n, n)
        Diagonal inertia matrix [kg m²].
    C : ndarray, shape (n, n)
        Damping matrix [N m s/rad].
    K : ndarray, shape (n, n)
        Stiffness matrix [N m/rad].
    """
    el = chain_elements(spec, with_load)
    n = el["J"].size
    J = np.diag(el["J"])
    K = _chain_matrix(el["k"], n)
    K[-1, -1] += el["k_ground"]
    C = _chain_matrix(el["c"], n) + np.diag(el["c_abs"])
    return J, C, K


def total_inertia(spec: EngineSpec) -> float:
    """Total constant inertia Σ J_i of the torsional model [kg m²] (the rigid-body equivalent).

    Parameters
    ----------
    spec : EngineSpec
        The engine: node inertias [kg m²] (engine nodes only, no load side).

    Returns
    -------
    float
        J_total [kg m²].
    """
    return float(np.sum(spec.node_inertias))


def input_names(spec: EngineSpec) -> list[str]:
    """Input torque names [N m]: ``T_damper, T_front, T_throw1..T_throwN, T_flywheel``.

    Parameters
    ----------
    spec : EngineSpec
        The engine (its node names).

    Returns
    -------
    list of str
        One name per engine node, front to back (the inputs are torques [N m]).
    """
    return ["T_" + name for name in spec.node_names]


def output_names(spec: EngineSpec) -> list[str]:
    """Output names (node speeds [rad/s]): ``w_damper, w_front, w_throw1.., w_flywheel``.

    Parameters
    ----------
    spec : EngineSpec
        The engine (its node names).

    Returns
    -------
    list of str
        One name per engine node, front to back (the outputs are speeds [rad/s]).
    """
    return ["w_" + name for name in spec.node_names]


def state_names(spec: EngineSpec) -> list[str]:
    """State names in the order of Eq. (2.27): ``w_damper, w_front, tw_front_damper, …``.

    ``w_<node>`` is the node speed θ̇_i [rad/s], ``tw_<node>_<previous>`` the twist
    θ_i − θ_{i−1} [rad] of the element in front of the node.

    Parameters
    ----------
    spec : EngineSpec
        The engine (its node names).

    Returns
    -------
    list of str
        The 2 n_nodes − 1 state names (17 for the inline six) of the engine-only model.
    """
    names = spec.node_names
    out = ["w_" + names[0]]
    for j in range(1, len(names)):
        out += ["w_" + names[j], f"tw_{names[j]}_{names[j - 1]}"]
    return out


def _speed_index(j: int) -> int:
    """State index of node j's speed (0-based node) in the Eq. (2.27) ordering."""
    return 0 if j == 0 else 2 * j - 1


def _twist_index(j: int) -> int:
    """State index of the twist θ_j − θ_{j−1} (j >= 1) in the Eq. (2.27) ordering."""
    return 2 * j


def assemble_inputs(spec: EngineSpec, throws=None, damper=0.0, front=0.0, flywheel=0.0,
                    n_samples: int | None = None) -> np.ndarray:
    """Stack node torques [N m] into the (n_nodes, N) input array of the model.

    ``throws`` (n_cyl, N) are the per-cylinder torques T_i of Eq. (2.22) (gas + mass-torque
    input), summed onto each cylinder's throw (or (n_throws, N) per throw; the same for an
    inline engine); ``damper``, ``front`` (belt-side auxiliaries, T_2) and ``flywheel`` (load and
    transmission-side auxiliaries, T_9) are scalars or (N,) arrays. All are torques *on* the
    nodes (positive accelerates): resisting magnitudes must be passed negated.

    Parameters
    ----------
    spec : EngineSpec
        The engine (number of cylinders).
    throws : ndarray, shape (n_cyl, N) or (n_throws, N), optional
        Per-cylinder (or per-throw) torques T_i [N m]; default none (zero).
    damper : float or ndarray, shape (N,)
        Torque on the damper wheel [N m].
    front : float or ndarray, shape (N,)
        Torque on the front end [N m] (the belt-side auxiliaries, negated).
    flywheel : float or ndarray, shape (N,)
        Torque on the flywheel [N m] (load and transmission-side auxiliaries, negated).
    n_samples : int, optional
        Number of samples N when no input is an array.

    Returns
    -------
    ndarray, shape (n_throws + 3, N)
        Node torques [N m], front to back.

    Raises
    ------
    vsensor.errors.VsensorError
        ``throws`` has neither n_cyl nor n_throws rows, or the inputs disagree on (or do not
        give) N.
    """
    parts = [np.asarray(damper, float), np.asarray(front, float), np.asarray(flywheel, float)]
    if throws is not None:
        throws = np.atleast_2d(np.asarray(throws, dtype=float))
        if throws.shape[0] not in (spec.n_cyl, spec.n_throws):
            raise VsensorError(f"assemble_inputs: throws needs {spec.n_cyl} rows (one per cylinder) or "
                               f"{spec.n_throws} (one per throw), got {throws.shape[0]}")
        if throws.shape[0] != spec.n_throws:  # per cylinder: each throw carries the sum of its cylinders'
            per_throw = np.zeros((spec.n_throws, throws.shape[1]))
            np.add.at(per_throw, spec.throw_index, throws)
            throws = per_throw
    lengths = {p.shape[-1] for p in parts if p.ndim > 0}
    if throws is not None:
        lengths.add(throws.shape[1])
    if n_samples is not None:
        lengths.add(int(n_samples))
    if len(lengths) != 1:
        raise VsensorError(f"assemble_inputs: inconsistent or unknown number of samples {sorted(lengths)}")
    n = lengths.pop()
    u = np.zeros((spec.n_throws + 3, n))
    u[0] = parts[0]
    u[1] = parts[1]
    if throws is not None:
        u[2:2 + spec.n_throws] = throws
    u[-1] = parts[2]
    return u


# ----------------------------------------------------------------------------- results
@dataclass(frozen=True)
class Simulation:
    """Result of :meth:`TorsionalModel.simulate`.

    Unpacks as ``theta, omega = model.simulate(...)``.

    Attributes
    ----------
    t : ndarray, shape (N,)
        Time [s].
    theta : ndarray, shape (n_nodes, N)
        Node angles [rad].
    omega : ndarray, shape (n_nodes, N)
        Node speeds [rad/s].
    alpha : ndarray, shape (n_nodes, N)
        Node accelerations [rad/s²] (exact, from the equations of motion).
    twist : ndarray, shape (n_nodes − 1, N)
        Element twists θ_{k+1} − θ_k [rad].
    states : ndarray, shape (N, n_states)
        The state vector (speeds [rad/s], twists [rad]) in the order of Eq. (2.27).
    node_names : tuple of str
        The node names, front to back.
    """

    t: np.ndarray
    theta: np.ndarray
    omega: np.ndarray
    alpha: np.ndarray
    twist: np.ndarray
    states: np.ndarray
    node_names: tuple

    def __iter__(self):
        return iter((self.theta, self.omega))

    def node(self, name: str) -> int:
        """Row index of a node by name (e.g. ``"flywheel"``).

        Parameters
        ----------
        name : str
            A node name of ``node_names``.

        Returns
        -------
        int
            The node's row [-] in ``theta``, ``omega`` and ``alpha``.
        """
        return list(self.node_names).index(name)


@dataclass(frozen=True)
class Modes:
    """Undamped modes of K φ = ω² J φ (:meth:`TorsionalModel.modes`).

    Attributes
    ----------
    frequencies_hz : ndarray, shape (n,)
        Natural frequencies [Hz], ascending, the first exactly 0 (rigid-body mode).
    shapes : ndarray, shape (n, n)
        Mode shapes as mass-normalised columns (φᵀ J φ = 1) [1/√(kg m²)].
    shapes_peak : ndarray, shape (n, n)
        The same columns scaled to max abs(φ) = 1 [-], the largest entry positive.
    node_names : tuple of str
        The node names, front to back (the rows of the shapes).
    """

    frequencies_hz: np.ndarray
    shapes: np.ndarray
    shapes_peak: np.ndarray
    node_names: tuple

    @property
    def first_elastic_hz(self) -> float:
        """Lowest non-zero natural frequency [Hz]."""
        return float(self.frequencies_hz[self.frequencies_hz > 0][0])


@dataclass(frozen=True)
class DampedMode:
    """One eigenvalue (pair) λ of the state matrix A (:meth:`TorsionalModel.damped_modes`).

    Attributes
    ----------
    natural_hz : float
        Natural frequency abs(λ)/2π [Hz].
    damped_hz : float
        Damped frequency abs(Im λ)/2π [Hz] (0 for a real eigenvalue).
    damping_ratio : float
        −Re λ/abs(λ) [-] (1 for a real eigenvalue, NaN for λ = 0).
    oscillatory : bool
        Im λ ≠ 0.
    eigenvalue : complex
        λ [1/s] (the one with Im λ ≥ 0 of a pair).
    """

    natural_hz: float
    damped_hz: float
    damping_ratio: float
    oscillatory: bool
    eigenvalue: complex


# ----------------------------------------------------------------------------- the model
class TorsionalModel:
    """The linear lumped torsional crankshaft model (Fig. 2.6, Eq. 2.23–2.29).

    ``TorsionalModel(spec)``; all results in SI units. State vector (Eq. 2.27), 17 states
    for the six: ``[θ̇1, θ̇2, θ2−θ1, θ̇3, θ3−θ2, …, θ̇9, θ9−θ8]``. Inputs: the node torques
    ``T_damper, T_front, T_throw1..6, T_flywheel`` [N m]. Outputs: all node speeds
    ``w_damper … w_flywheel`` [rad/s]. (The thesis writes the output as y = θ̇1, Eq. 2.29,
    but the CAD sensor sits on the flywheel, the last node; all speeds are given and the
    flywheel speed is the one the sensor sees.)

    Parameters
    ----------
    spec : EngineSpec
        The engine: node inertias [kg m²], relative springs [N m/rad] and dampers
        [N m s/rad], absolute dampers [N m s/rad], and the load side ``spec.load``.
    with_load : bool
        Append the load side (coupling and dynamometer, ``spec.load``) behind the flywheel;
        its speed controller's integrator adds one state.

    Attributes
    ----------
    spec : EngineSpec
        The engine.
    with_load : bool
        Whether the load side is modelled.
    n_nodes : int
        Number of nodes [-] (n_throws + 3, or n_throws + 5 with the load side).
    n_states : int
        Number of states [-] (2 n_nodes − 1, plus the controller's integrator).
    node_names : tuple of str
        The node names, front to back.
    J : ndarray, shape (n_nodes, n_nodes)
        Inertia matrix [kg m²] of Eq. (2.26) (:func:`torsional_matrices`).
    C : ndarray, shape (n_nodes, n_nodes)
        Damping matrix [N m s/rad] of Eq. (2.26).
    K : ndarray, shape (n_nodes, n_nodes)
        Stiffness matrix [N m/rad] of Eq. (2.26).
    J_total : float
        Total inertia of the engine nodes [kg m²] (:func:`total_inertia`).
    A : ndarray, shape (n_states, n_states)
        State matrix of Eq. (2.29) in the Eq. (2.27) order (SI: the states are speeds
        [rad/s] and twists [rad]).
    B : ndarray, shape (n_states, n_nodes)
        Input matrix [rad/s² per N m = 1/(kg m²)] of Eq. (2.29).
    """

    def __init__(self, spec: EngineSpec, with_load: bool = False):
        self.spec = spec
        self.with_load = bool(with_load)
        self._el = chain_elements(spec, self.with_load)
        self.n_nodes = self._el["J"].size
        self._integral = self._el["k_ground"] > 0.0
        self.n_states = 2 * self.n_nodes - 1 + (1 if self._integral else 0)
        self.node_names = tuple(self._el["names"])
        self.J, self.C, self.K = torsional_matrices(spec, self.with_load)
        self.J_total = total_inertia(spec)
        self.A, self.B = self._state_matrices()
        self._disc_cache: dict = {}

    @property
    def flywheel_index(self) -> int:
        """Node index [-] of the flywheel (where the crank-angle sensor sits)."""
        return self.spec.n_throws + 2

    def _pad_inputs(self, u: np.ndarray) -> np.ndarray:
        """Engine-only inputs (n_throws + 3 rows) padded with zero torque on the load nodes."""
        if u.ndim == 2 and u.shape[0] == self.spec.n_throws + 3 and self.n_nodes > u.shape[0]:
            u = np.vstack([u, np.zeros((self.n_nodes - u.shape[0], u.shape[1]))])
        return u

    # ------------------------------------------------------------------ structure
    @property
    def matrices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(J [kg m²], C [N m s/rad], K [N m/rad])`` of Eq. (2.26), see :func:`torsional_matrices`."""
        return self.J, self.C, self.K

    def _state_matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """A (n_states, n_states), B (n_states, n_nodes) in the Eq. (2.27) state order."""
        n = self.n_nodes
        ns = self.n_states
        jinv = 1.0 / np.diag(self.J)
        D = np.diff(np.eye(n), axis=0)  # (n-1, n): (Dθ)_k = θ_{k+1} − θ_k
        kd = np.diag(self._el["k"])
        # z = [ω (n), δ (n-1)(, e)]:  ω̇ = J⁻¹(−C ω − Dᵀ Kd δ − k_g e e_last + T),  δ̇ = D ω,
        # ė = ω_last (K = Dᵀ Kd D + k_g e_last e_lastᵀ; e is the last node's integrated speed)
        Az = np.zeros((ns, ns))
        Az[:n, :n] = -jinv[:, None] * self.C
        Az[:n, n:2 * n - 1] = -jinv[:, None] * (D.T @ kd)
        Az[n:2 * n - 1, :n] = D
        if self._integral:
            Az[n - 1, -1] = -jinv[-1] * self._el["k_ground"]
            Az[-1, n - 1] = 1.0
        Bz = np.zeros((ns, n))
        Bz[:n, :n] = np.diag(jinv)
        perm = self._perm()  # state index -> z index
        A = Az[np.ix_(perm, perm)]
        B = Bz[perm, :]
        return A, B

    def _perm(self) -> np.ndarray:
        n = self.n_nodes
        perm = np.empty(self.n_states, dtype=int)
        for j in range(n):
            perm[_speed_index(j)] = j
            if j >= 1:
                perm[_twist_index(j)] = n + j - 1
        if self._integral:
            perm[-1] = self.n_states - 1  # the controller's integrator state comes last
        return perm

    @property
    def speed_rows(self) -> np.ndarray:
        """Indices [-] of the node speeds [rad/s] in the state vector (the output matrix rows)."""
        return np.array([_speed_index(j) for j in range(self.n_nodes)])

    @property
    def twist_rows(self) -> np.ndarray:
        """Indices [-] of the twists θ_j − θ_{j−1} [rad], j = 1..n−1, in the state vector."""
        return np.array([_twist_index(j) for j in range(1, self.n_nodes)])

    def output_matrix(self) -> np.ndarray:
        """Output matrix selecting all node speeds (Eq. 2.29 extended to every node).

        Returns
        -------
        ndarray, shape (n_nodes, n_states)
            C_out [-] of zeros and ones: y = C_out x are the node speeds [rad/s].
        """
        c = np.zeros((self.n_nodes, self.n_states))
        c[np.arange(self.n_nodes), self.speed_rows] = 1.0
        return c

    def acceleration_matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """Matrices of the node accelerations θ̈ = C_a x + D_a u [rad/s²].

        Returns
        -------
        C_a : ndarray, shape (n_nodes, n_states)
            State to acceleration [rad/s² per state unit].
        D_a : ndarray, shape (n_nodes, n_nodes)
            Torque to acceleration [rad/s² per N m] (diagonal 1/J_i).
        """
        rows = self.speed_rows
        return self.A[rows, :], self.B[rows, :]

    def state_space(self):
        """The continuous LTI model Eq. (2.28)–(2.29) as a :class:`control.StateSpace`.

        17 named states (Eq. 2.27), named inputs ``T_damper … T_flywheel`` [N m] and outputs
        ``w_damper … w_flywheel`` [rad/s] (all node speeds; the CAD sensor reads
        ``w_flywheel``).

        Returns
        -------
        control.StateSpace
            A, B, C_out (:meth:`output_matrix`) and D = 0, named ``torsional_crankshaft``.
        """

        names = self.node_names
        states = ["w_" + names[0]]
        for j in range(1, len(names)):
            states += ["w_" + names[j], f"tw_{names[j]}_{names[j - 1]}"]
        if self._integral:
            states.append("int_" + names[-1])
        return _control().ss(
            self.A, self.B, self.output_matrix(), np.zeros((self.n_nodes, self.n_nodes)),
            inputs=["T_" + n for n in names], outputs=["w_" + n for n in names], states=states,
            name="torsional_crankshaft",
        )

    # ------------------------------------------------------------------ modes
    def modes(self) -> Modes:
        """Undamped natural frequencies [Hz] and mode shapes: K φ = ω² J φ (scipy eigh).

        The chain has exactly one rigid-body mode (ω = 0, φ ∝ ones); eigenvalues below
        1e-9 of the largest are set to exactly 0.

        Returns
        -------
        Modes
            Frequencies [Hz] ascending and the mass-normalised and peak-scaled shapes.
        """
        import scipy.linalg  # loaded when needed (start-up)
        w2, phi = scipy.linalg.eigh(self.K, self.J)
        w2 = np.where(np.abs(w2) < 1e-9 * np.max(np.abs(w2)), 0.0, w2)
        freq = np.sqrt(np.maximum(w2, 0.0)) / (2.0 * math.pi)
        peak = phi / np.max(np.abs(phi), axis=0)
        idx = np.argmax(np.abs(peak), axis=0)
        peak = peak * np.sign(peak[idx, np.arange(peak.shape[1])])
        return Modes(freq, phi, peak, self.node_names)

    def damped_modes(self) -> list[DampedMode]:
        """Eigenvalues of A as damped modes, ascending natural frequency.

        Returns
        -------
        list of DampedMode
            One entry per complex-conjugate pair, one per real eigenvalue; frequencies
            [Hz], damping ratio [-].
        """
        lam = np.linalg.eigvals(self.A)
        scale = np.max(np.abs(lam))
        out = []
        for l in lam:
            if l.imag < -1e-9 * scale:
                continue
            mag = abs(l)
            osc = abs(l.imag) > 1e-9 * scale
            if mag <= 1e-12 * scale:
                zeta = float("nan")
            else:
                zeta = -l.real / mag if osc else 1.0
            out.append(DampedMode(mag / (2 * math.pi), abs(l.imag) / (2 * math.pi) if osc else 0.0,
                                  zeta, bool(osc), complex(l)))
        out.sort(key=lambda m: m.natural_hz)
        return out

    # ------------------------------------------------------------------ throw → flywheel
    def frequency_response(self, f_hz, input_rows=None, output: str = "speed") -> np.ndarray:
        """Frequency response G(jω) from node torques [N m] to node speed or acceleration.

        Returns (n_nodes_out=n_nodes, n_inputs, len(f)) complex: [rad/s / N m] for
        ``output="speed"``, [rad/s² / N m] for ``output="acceleration"``.
        ``input_rows`` selects inputs (default all nodes).

        Parameters
        ----------
        f_hz : float or array_like
            Frequencies f [Hz].
        input_rows : array_like of int, optional
            The input nodes (0-based) whose responses are returned; default all.
        output : {"speed", "acceleration"}
            Node speed [rad/s] or acceleration [rad/s²] as the output.

        Returns
        -------
        ndarray, complex, shape (n_nodes, n_inputs, len(f))
            G(j2πf): [rad/s per N m] for ``"speed"``, [rad/s² per N m] for
            ``"acceleration"``.
        """
        f = np.atleast_1d(np.asarray(f_hz, dtype=float))
        cols = np.arange(self.n_nodes) if input_rows is None else np.asarray(input_rows)
        B = self.B[:, cols]
        Cy = self.output_matrix()
        out = np.empty((self.n_nodes, len(cols), len(f)), dtype=complex)
        eye = np.eye(self.n_states)
        for k, fk in enumerate(f):
            s = 2j * math.pi * fk
            g = Cy @ np.linalg.solve(s * eye - self.A, B)
            if output == "acceleration":
                g = s * g
            elif output != "speed":
                raise VsensorError(f"frequency_response: output must be 'speed' or 'acceleration', got {output!r}")
            out[:, :, k] = g
        return out

    def _throw_cols(self) -> np.ndarray:
        """The node of each cylinder's throw (one entry per cylinder)."""
        return 2 + self.spec.throw_index

    def throw_to_flywheel_frequency_response(self, f_hz) -> np.ndarray:
        """H_i(jω) from throw torque T_i to the equivalent flywheel torque, (n_cyl, len(f)).

        Defined as T_i [N m] → J_total · θ̈_flywheel [N m] (dimensionless), Fig. 2.7: the
        torque a rigid crankshaft of the same total inertia J_total = Σ J_i would need to
        show the flywheel acceleration. For a rigid body (and without absolute damping) H ≡ 1,
        so H_i → 1 at low frequency and the deviation from 1 is the torsion (with absolute
        damping H_i → 0 below ~Σ C_i / (2π J_total) ≈ 0.06 Hz, exactly like the rigid body,
        see :func:`rigid_body_frequency_response`).

        Parameters
        ----------
        f_hz : float or array_like
            Frequencies f [Hz].

        Returns
        -------
        ndarray, complex, shape (n_cyl, len(f))
            H_i(j2πf) [-] of each throw.
        """
        g = self.frequency_response(f_hz, input_rows=self._throw_cols(), output="acceleration")
        return self.J_total * g[self.flywheel_index]

    def throw_to_flywheel_impulse_response(self, t) -> np.ndarray:
        """Impulse responses h_i(t) of the SISO systems of Fig. 2.7 / Eq. (2.30), (n_cyl, N) [1/s].

        h_i is the response of J_total · θ̈_flywheel [N m] to a unit torque impulse [N m s]
        on throw i (the inverse Laplace transform of
        :meth:`throw_to_flywheel_frequency_response`); ``t`` [s] uniform, starting at 0.
        The throws' acceleration transfer has no direct feedthrough, so h_i is finite.

        Parameters
        ----------
        t : ndarray, shape (N,)
            Uniform time grid [s] starting at 0.

        Returns
        -------
        ndarray, shape (n_cyl, N)
            h_i(t) [1/s] of each throw.
        """
        import scipy.linalg  # loaded when needed (start-up)
        t = np.asarray(t, dtype=float)
        dt = self._uniform_dt(t)
        ca, _ = self.acceleration_matrices()
        phi = scipy.linalg.expm(self.A * dt)
        x = self.B[:, self._throw_cols()].copy()  # state right after a unit impulse
        c9 = ca[self.flywheel_index]
        h = np.empty((self.spec.n_cyl, len(t)))
        for k in range(len(t)):
            h[:, k] = c9 @ x
            x = phi @ x
        return self.J_total * h

    def equivalent_flywheel_torque(self, t, throw_torques, method: str = "simulate") -> np.ndarray:
        """T_cs = Σ_i h_i * T_i [N m], Eq. (2.30): J_total · θ̈_flywheel caused by the throws.

        ``throw_torques`` (n_cyl, N) [N m] on the uniform grid ``t`` [s], zero before t[0].
        ``method="convolve"`` evaluates Eq. (2.30) literally (discrete convolution with the
        impulse responses, O(N²)-ish, for checks); ``"simulate"`` runs the state space with
        only throw inputs and zero initial state (same result, first-order-hold exact).

        Parameters
        ----------
        t : ndarray, shape (N,)
            Uniform time grid [s].
        throw_torques : ndarray, shape (n_cyl, N)
            Throw torques T_i [N m] on ``t`` (zero before ``t[0]``).
        method : {"simulate", "convolve"}
            State-space simulation or the literal convolution of Eq. (2.30).

        Returns
        -------
        ndarray, shape (N,)
            T_cs [N m] = J_total · θ̈_flywheel caused by the throws.
        """
        tt = np.asarray(throw_torques, dtype=float)
        t = np.asarray(t, dtype=float)
        if method == "convolve":
            dt = self._uniform_dt(t)
            h = self.throw_to_flywheel_impulse_response(t - t[0])
            return sum(np.convolve(h[i], tt[i])[: len(t)] * dt for i in range(self.spec.n_cyl))
        if method != "simulate":
            raise VsensorError(f"equivalent_flywheel_torque: unknown method {method!r}")
        u = assemble_inputs(self.spec, throws=tt)
        sim = self.simulate(t, u, omega0=0.0, omega_ref=0.0)
        return self.J_total * sim.alpha[self.flywheel_index]

    # ------------------------------------------------------------------ simulation
    @staticmethod
    def _uniform_dt(t: np.ndarray) -> float:
        if t.ndim != 1 or len(t) < 2:
            raise VsensorError("time grid t must be 1-D with at least two samples")
        d = np.diff(t)
        dt = float(np.mean(d))
        if dt <= 0 or np.max(np.abs(d - dt)) > 1e-6 * dt:
            raise VsensorError("time grid t must be strictly increasing and uniform")
        return dt

    def discretize(self, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """First-order-hold discretisation (Φ, Γ0, Γ1) for step ``dt`` [s].

        x_{k+1} = Φ x_k + Γ0 u_k + Γ1 (u_{k+1} − u_k), exact for inputs linear between
        samples (from one matrix exponential of the augmented system).

        Parameters
        ----------
        dt : float
            Sample step [s].

        Returns
        -------
        Phi : ndarray, shape (n_states, n_states)
            State transition matrix Φ = e^{A dt} [-].
        Gamma0, Gamma1 : ndarray, shape (n_states, n_nodes)
            Input matrices Γ0, Γ1 [state unit per N m] of the first-order hold.
        """
        import scipy.linalg  # loaded when needed (start-up)
        key = round(dt, 15)
        if key in self._disc_cache:
            return self._disc_cache[key]
        ns, ni = self.n_states, self.n_nodes
        m = np.zeros((ns + 2 * ni, ns + 2 * ni))
        m[:ns, :ns] = self.A * dt
        m[:ns, ns:ns + ni] = self.B * dt
        m[ns:ns + ni, ns + ni:] = np.eye(ni)
        e = scipy.linalg.expm(m)
        out = (e[:ns, :ns], e[:ns, ns:ns + ni], e[:ns, ns + ni:])
        self._disc_cache[key] = out
        return out

    def _recurse(self, dt: float, x0: np.ndarray, w: np.ndarray) -> np.ndarray:
        """States (N, n_states) of x_{k+1} = Φ x_k + w_k from x0, w (n_states, N−1).

        Diagonalised: each mode z = V⁻¹x obeys z_{k+1} = λ z_k + (V⁻¹w)_k, a first-order
        recursion run by :func:`scipy.signal.lfilter` (C speed). Falls back to a plain loop
        if the eigenvector matrix is ill-conditioned (never for a damped chain).
        """
        import scipy.signal  # loaded when needed (start-up)

        phi = self.discretize(dt)[0]
        key = ("modal", round(dt, 15))
        if key not in self._disc_cache:
            lam, V = np.linalg.eig(phi)
            ok = np.linalg.cond(V) < 1e8
            self._disc_cache[key] = (lam, V, np.linalg.inv(V) if ok else None)
        lam, V, Vinv = self._disc_cache[key]
        n = w.shape[1] + 1
        if Vinv is not None:
            z0 = Vinv @ x0
            zw = Vinv @ w
            Z = np.empty((self.n_states, n), dtype=complex)
            Z[:, 0] = z0
            for i in range(self.n_states):
                Z[i, 1:] = scipy.signal.lfilter([1.0], [1.0, -lam[i]], zw[i], zi=[lam[i] * z0[i]])[0]
            X = (V @ Z).real.T
            X[0] = x0
            return X
        X = np.empty((n, self.n_states))
        X[0] = x = x0
        phit, wt = phi.T.copy(), w.T
        for k in range(n - 1):
            x = x @ phit + wt[k]
            X[k + 1] = x
        return X

    def initial_state(self, omega0: float = 0.0) -> np.ndarray:
        """State with every node at speed ``omega0`` [rad/s] and zero twist.

        Parameters
        ----------
        omega0 : float
            Speed of every node [rad/s].

        Returns
        -------
        ndarray, shape (n_states,)
            The state vector (speeds [rad/s], twists [rad]) in the Eq. (2.27) order.
        """
        x = np.zeros(self.n_states)
        x[self.speed_rows] = omega0
        return x

    def simulate(self, t, inputs, x0=None, omega0: float = 0.0, theta0: float = 0.0,
                 omega_ref: float | None = None) -> Simulation:
        """Simulate the linear model for node torques ``inputs`` (n_nodes, N) [N m] on ``t`` [s].

        ``t`` must be uniform (first-order-hold discretisation with one matrix exponential,
        exact for piecewise-linear inputs; 50 cycles at 0.5° take well under a second).
        Start: every node at ``omega0`` [rad/s], zero twist, node angles ``theta0`` [rad]
        (or the full state ``x0`` in Eq. 2.27 order).

        ``omega_ref`` [rad/s]: the absolute dampers act on θ̇_i − ω_ref. The mean bearing
        loss belongs to the friction model (Eq. 4.2), so by default (``None``)
        ω_ref = ``omega0``: a balanced torque set then keeps the mean speed at ``omega0``
        instead of being braked by Σ C_i ω̄ (≈ 130 N m at 1200 RPM for the preset). Pass
        ``omega_ref=0`` for the plain LTI system of Eq. (2.29).

        Angles: θ_1 by trapezoidal integration of θ̇_1, the other nodes from the twists.

        Parameters
        ----------
        t : ndarray, shape (N,)
            Uniform time grid [s].
        inputs : ndarray, shape (n_nodes, N)
            Node torques [N m] (:func:`assemble_inputs`); with the load side, engine-only
            inputs (n_throws + 3 rows) are padded with zero torque on the load nodes.
        x0 : ndarray, shape (n_states,), optional
            Initial state in the Eq. (2.27) order (speeds [rad/s], twists [rad]); default
            :meth:`initial_state` of ``omega0``.
        omega0 : float
            Initial speed of every node [rad/s].
        theta0 : float
            Initial angle of the first node [rad].
        omega_ref : float, optional
            Reference speed [rad/s] of the absolute dampers; default ``omega0``.

        Returns
        -------
        Simulation
            Angles [rad], speeds [rad/s], accelerations [rad/s²], twists [rad], states.

        Raises
        ------
        vsensor.errors.VsensorError
            Inputs of the wrong shape or not finite, a non-uniform ``t``, or an ``x0`` of
            the wrong size.
        """
        import scipy.linalg  # loaded when needed (start-up)
        t = np.asarray(t, dtype=float)
        u = self._pad_inputs(np.asarray(inputs, dtype=float))
        if u.ndim != 2 or u.shape[0] != self.n_nodes or u.shape[1] != t.shape[0]:
            raise VsensorError(
                f"simulate: inputs must have shape ({self.n_nodes}, {t.shape[0]}), got {u.shape}")
        if not np.all(np.isfinite(u)):
            raise VsensorError("simulate: inputs contain non-finite values")
        dt = self._uniform_dt(t)
        if omega_ref is None:
            omega_ref = omega0
        if omega_ref:
            u = u + self._el["c_abs"][:, None] * omega_ref
        x = self.initial_state(omega0) if x0 is None else np.asarray(x0, dtype=float).copy()
        if x.shape != (self.n_states,):
            raise VsensorError(f"simulate: x0 must have {self.n_states} entries")
        phi, g0, g1 = self.discretize(dt)
        w = (g0 - g1) @ u[:, :-1] + g1 @ u[:, 1:]  # (ns, N-1): Γ0 u_k + Γ1 (u_{k+1} - u_k)
        if omega_ref and self._integral:
            # the controller integrates ω_dyno − ω_ref: a constant input −ω_ref on ė
            b = np.zeros(self.n_states)
            b[-1] = -omega_ref
            m = np.zeros((self.n_states + 1, self.n_states + 1))
            m[:-1, :-1] = self.A * dt
            m[:-1, -1] = b * dt
            w = w + scipy.linalg.expm(m)[:-1, -1][:, None]
        X = self._recurse(dt, x, w)
        omega = X[:, self.speed_rows].T
        twist = X[:, self.twist_rows].T
        ca, da = self.acceleration_matrices()
        alpha = ca @ X.T + da @ u
        theta = np.empty_like(omega)
        th1 = theta0 + np.concatenate(([0.0], np.cumsum(0.5 * (omega[0, 1:] + omega[0, :-1]) * dt)))
        theta[0] = th1
        theta[1:] = th1 + np.cumsum(twist, axis=0)
        return Simulation(t, theta, omega, alpha, twist, X, self.node_names)

    def steady_state_cycle(self, t_cycle, inputs_cycle, n_cycles: int = 5, omega0: float = 0.0,
                           omega_ref: float | None = None) -> Simulation:
        """Simulate a periodic input for ``n_cycles`` periods and return the last one.

        ``t_cycle`` (N,) [s] uniform samples of one period *without* the end point
        (period = N·dt); ``inputs_cycle`` (n_nodes, N) [N m]. The returned
        :class:`Simulation` has ``t`` = ``t_cycle`` (the last period, shifted back).

        Parameters
        ----------
        t_cycle : ndarray, shape (N,)
            Uniform time samples [s] of one period, without the end point.
        inputs_cycle : ndarray, shape (n_nodes, N)
            Node torques [N m] over one period.
        n_cycles : int
            Number of periods [-] simulated (the last one is returned).
        omega0 : float
            Initial speed of every node [rad/s].
        omega_ref : float, optional
            Reference speed [rad/s] of the absolute dampers; default ``omega0``
            (:meth:`simulate`).

        Returns
        -------
        Simulation
            The last period: angles [rad], speeds [rad/s], accelerations [rad/s²], twists
            [rad], states, on ``t_cycle`` [s].
        """
        t_cycle = np.asarray(t_cycle, dtype=float)
        u = np.asarray(inputs_cycle, dtype=float)
        n = len(t_cycle)
        dt = self._uniform_dt(t_cycle)
        tt = t_cycle[0] + dt * np.arange(n * n_cycles)
        sim = self.simulate(tt, np.tile(u, (1, n_cycles)), omega0=omega0, omega_ref=omega_ref)
        sl = slice(n * (n_cycles - 1), None)
        return Simulation(t_cycle.copy(), sim.theta[:, sl], sim.omega[:, sl], sim.alpha[:, sl],
                          sim.twist[:, sl], sim.states[sl], self.node_names)

    # ------------------------------------------------------------------ tables
    def element_table(self) -> list[dict]:
        """Rows describing the model's nodes and elements (for tables and :func:`vsensor.plotting.diagram`).

        Returns
        -------
        list of dict
            One row per node, ``{"kind": "node", "index", "name", "J" [kg m²], "C_abs"
            [N m s/rad]}``, then one per element, ``{"kind": "element", "index", "name",
            "K" [N m/rad], "C_rel" [N m s/rad]}``; indices 1-based.
        """
        rows = []
        names = self.node_names
        for j, name in enumerate(names):
            rows.append({"kind": "node", "index": j + 1, "name": name,
                         "J": float(self.J[j, j]), "C_abs": float(self._el["c_abs"][j])})
        for k in range(self.n_nodes - 1):
            rows.append({"kind": "element", "index": k + 1, "name": f"{names[k]}-{names[k + 1]}",
                         "K": float(self._el["k"][k]), "C_rel": float(self._el["c"][k])})
        return rows


def rigid_body_frequency_response(f_hz, spec: EngineSpec, include_absolute_damping: bool = True,
                                  normalised: bool = True) -> np.ndarray:
    """Frequency response of the rigid crankshaft (all nodes locked) [complex, (len(f),)].

    Torque → speed 1/(J_total s + ΣC_abs) [rad/s / N m], or with ``normalised=True`` torque
    → J_total·θ̈ (dimensionless, J_total s/(J_total s + ΣC_abs)), comparable with
    :meth:`TorsionalModel.throw_to_flywheel_frequency_response`. Rigid-body equivalent of
    Eq. (2.16) with constant inertia.

    Parameters
    ----------
    f_hz : float or array_like
        Frequencies f [Hz].
    spec : EngineSpec
        The engine: node inertias [kg m²] and absolute dampers [N m s/rad].
    include_absolute_damping : bool
        Include Σ C_abs (the bearings to the block); else a free rigid body.
    normalised : bool
        Return torque → J_total·θ̈ [-] instead of torque → speed [rad/s per N m].

    Returns
    -------
    ndarray, complex, shape (len(f),)
        The frequency response, [-] with ``normalised=True``, else [rad/s per N m].
    """
    s = 2j * math.pi * np.atleast_1d(np.asarray(f_hz, dtype=float))
    jt = total_inertia(spec)
    c = float(np.sum(spec.absolute_damping)) if include_absolute_damping else 0.0
    g = 1.0 / (jt * s + c)
    return jt * s * g if normalised else g


def rigid_body_free_motion(theta, omega_mean: float, spec: EngineSpec) -> tuple[np.ndarray, np.ndarray]:
    """Speed and acceleration of the rigid crankshaft rolling freely (no external torque).

    With T_gas = T_fric = T_load = T_aux = 0 Eq. (2.16) conserves the kinetic energy
    ½ J(θ) θ̇² (Eq. 2.6), so θ̇(θ) = ω̄ sqrt(J̄ / J(θ)) with J̄ the cycle mean of J(θ) (so ω̄
    [rad/s] is about the mean speed) and θ̈ = −f(θ) θ̇² / J(θ) [rad/s²]. Along this motion
    the full mass torque Eq. (2.13) is exactly zero, which makes it a test of the
    constant-inertia-and-speed approximation Eq. (2.15). θ [rad] engine crank angle.

    Parameters
    ----------
    theta : float or ndarray
        Engine crank angle θ [rad].
    omega_mean : float
        Speed scale ω̄ [rad/s] (about the mean speed).
    spec : EngineSpec
        The engine (inertias [kg m²], oscillating mass [kg], geometry).

    Returns
    -------
    omega : ndarray
        θ̇(θ) [rad/s], the shape of ``theta``.
    alpha : ndarray
        θ̈(θ) [rad/s²], the shape of ``theta``.
    """

    th = np.asarray(theta, dtype=float)
    grid = np.linspace(0.0, 4.0 * math.pi, 2881)[:-1]
    j_mean = float(np.mean(inertia(grid, spec)))
    j = inertia(th, spec)
    omega = float(omega_mean) * np.sqrt(j_mean / j)
    alpha = -inertia_derivative_factor(th, spec) * omega**2 / j
    return omega, alpha

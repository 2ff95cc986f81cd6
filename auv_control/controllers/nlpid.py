r"""
Saturation-based nonlinear PID (NLPID) of paper 002 (Guerrero et al., Mechatronics 2019).

Per axis ``j`` (depth ``z``, yaw ``psi``) with error :math:`e = \eta - \eta_d`
(yaw error wrapped to [-pi, pi]), the feedback of eq. (24)-(27) is

.. math::

    \tau_{NLPID} = u(e; b_p, d_p, \mu_p) + u(\textstyle\int e; b_i, d_i, \mu_i)
                    + u(\dot e; b_d, d_d, \mu_d)

    u(h; b, d, \mu) = \begin{cases} b\,|h|^{\mu - 1} h & |h| > d \\
                                      b\,d^{\mu - 1} h & |h| \le d \end{cases}

(eq. (23) with (22): the gain is constant, :math:`b d^{\mu-1}`, inside the linear region
:math:`|h| \le d` and decays as :math:`|h|^{\mu-1}` outside; ``u`` is continuous at
:math:`|h| = d`). The complete law, eq. (31), adds model compensation with the
controller's *nominal* parameters (never the plant's truth):

.. math::

    \tau = M \ddot\eta_d + D(\nu) \dot\eta_d + g - \tau_{NLPID}

with :math:`D(\nu) = d_l + d_q |\nu|` evaluated at the estimated velocity and, for
heave, :math:`g = B - W` (the thrust that cancels the net buoyancy; NED: +9 N down).

Decisions (see ``docs/controllers.md``):

* Table 2's third column holds the exponents :math:`\mu` (printed ``u``).
* Units: depth in m, yaw in rad, forces N, torques N m. With yaw in degrees the linear
  region of the yaw P term would be 0.015 deg, far below the heading sensor's resolution.
* Eq. (31) is the same law as (24) rewritten: with :math:`K'_p = K_p - K_i/\alpha`,
  :math:`K'_i = K_i/\alpha` and :math:`\zeta = \alpha\int e + e` (eq. (30) when
  :math:`e(0) = 0`),
  :math:`K'_p e + K'_i\zeta = K_p e + K_i \int e` identically when the gains are evaluated
  at the arguments of (25)-(27). We implement (24) inside (31). :math:`\alpha` cancels
  and has no effect on the command, so it is not a parameter; it matters only to the
  proof, whose condition (44) :math:`\alpha < D/M` :func:`alpha_bound` evaluates for the
  nominal model (0.156 1/s with the defaults: any alpha in (0, 0.156) satisfies it).
* The integral is the forward rectangle rule: the I term of step k uses
  :math:`I_{k-1} = \sum_{j<k} e_j \Delta t_j`, and :math:`I_k = I_{k-1} + e_k \Delta t_k`
  is formed after the command, so the integral is strictly causal and the anti-windup
  decision sees the command of step k. Conditional integration: not integrated while the
  command is saturated in the direction the error would push it further; and
  :math:`|I| \le I_{max}` (``nlpid.<axis>.integral_limit``).

One implementation for one run and for many: :meth:`NlpidController.step` and the
functions below do their clipping, branching and trigonometry through a math namespace
(:data:`~auv_sim.sde.SCALAR_MATH` by default, floats; with
:data:`~auv_sim.sde.ARRAY_MATH` and arrays of runs in the estimate and the state, the
same code computes every run's command at once, see :mod:`auv_control.batch`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Dict, Mapping, Optional, Tuple, Union

from auv_msgs_py.samples import BodyWrench, ObserverGain, ReferenceSample, VehicleState
from auv_sim.sde import SCALAR_MATH


def saturated_term(h: float, b: float, d: float, mu: float, xp: Any = SCALAR_MATH) -> float:
    r"""
    Return :math:`u(h; b, d, \mu)` of eq. (23)/(25)-(27) (see module docstring).

    Computed as :math:`b \max(|h|, d)^{\mu - 1} h`, the two cases in one expression.

    Parameters
    ----------
    h : float
        Error, its integral or its derivative (axis units).
    b : float
        Gain :math:`b > 0` (N or N m per unit^mu).
    d : float
        Half-width of the linear region :math:`d > 0` (axis units).
    mu : float
        Exponent :math:`\mu \in [0, 1]`.
    xp : namespace
        Math namespace (:data:`~auv_sim.sde.ARRAY_MATH` when ``h`` is an array).

    """
    return _term(h, b, d, mu - 1.0, xp)


def _term(h: float, b: float, d: float, exponent: float, xp: Any) -> float:
    return b * xp.maximum(abs(h), d) ** exponent * h


def wrap_angle(angle_rad: float, xp: Any = SCALAR_MATH) -> float:
    """Return ``angle_rad`` wrapped to [-pi, pi] (atan2 of its sine and cosine)."""
    return xp.atan2(xp.sin(angle_rad), xp.cos(angle_rad))


@dataclass(frozen=True)
class AxisGains:
    """NLPID gains of one axis (Table 2 row triplets: b, d, mu for P, I, D)."""

    b_p: float
    d_p: float
    mu_p: float
    b_i: float
    d_i: float
    mu_i: float
    b_d: float
    d_d: float
    mu_d: float

    def __post_init__(self) -> None:
        """Form (b, d, mu - 1) of each term once; :meth:`feedback` only looks them up."""
        object.__setattr__(self, '_terms', ((self.b_p, self.d_p, self.mu_p - 1.0),
                                            (self.b_i, self.d_i, self.mu_i - 1.0),
                                            (self.b_d, self.d_d, self.mu_d - 1.0)))

    def feedback(self, e: float, e_int: float, e_dot: float, xp: Any = SCALAR_MATH
                 ) -> Tuple[float, float, float]:
        """Return the P, I and D terms of eq. (24) (N or N m): :func:`saturated_term`."""
        (bp, dp, ep), (bi, di, ei), (bd, dd, ed) = self._terms
        return _term(e, bp, dp, ep, xp), _term(e_int, bi, di, ei, xp), _term(e_dot, bd, dd, ed, xp)

    def linear_gains(self) -> Tuple[float, float, float]:
        r"""Return the gains inside the linear regions: :math:`b d^{\mu - 1}` for P, I, D."""
        return (self.b_p * self.d_p ** (self.mu_p - 1.0), self.b_i * self.d_i ** (self.mu_i - 1.0),
                self.b_d * self.d_d ** (self.mu_d - 1.0))


@dataclass(frozen=True)
class LinearGains:
    """
    Linear gains of one axis: the PD and PID baselines of paper 002 (Sec. 4.6).

    With ``k_i = 0`` it is the PD. The law is the same class as the NLPID (its terms are
    linear instead of saturated), so the baselines share its integrator, anti-windup,
    compensation and limits.
    """

    k_p: float
    k_i: float = 0.0
    k_d: float = 0.0

    def feedback(self, e: float, e_int: float, e_dot: float, xp: Any = SCALAR_MATH
                 ) -> Tuple[float, float, float]:
        """Return the P, I and D terms (N or N m)."""
        return self.k_p * e, self.k_i * e_int, self.k_d * e_dot

    def linear_gains(self) -> Tuple[float, float, float]:
        """Return (k_p, k_i, k_d)."""
        return self.k_p, self.k_i, self.k_d


#: Table 2 of paper 002, depth row (z in m, force in N).
TABLE2_DEPTH = AxisGains(b_p=20.0, d_p=0.05, mu_p=0.1, b_i=15.0, d_i=0.25, mu_i=0.2,
                         b_d=13.0, d_d=0.25, mu_d=0.2)
#: Table 2 of paper 002, yaw row (psi in rad, torque in N m).
TABLE2_YAW = AxisGains(b_p=4.5, d_p=0.015, mu_p=0.2, b_i=1.0, d_i=0.015, mu_i=0.2,
                       b_d=0.2, d_d=0.15, mu_d=0.2)
#: The default yaw gains: Table 2 with b_d = 4.0 instead of 0.2. With the printed b_d the
#: yaw loop is unstable in its linear region at 25 Hz, and at every rate with the 50 ms
#: thruster lag (``auv gains``: spectral radius 1.040 at 25 Hz; stable for b_d in about
#: 2.1 .. 44); it shows as a limit cycle of a few degrees. b_d = 4.0 gives a radius of 0.991
#: and cuts the yaw RMSE of the paper 002 mission from 2.35 deg to 0.23 deg. The paper's
#: own gains stay available (config/paper002_table2.yaml).
DEFAULT_YAW = AxisGains(b_p=4.5, d_p=0.015, mu_p=0.2, b_i=1.0, d_i=0.015, mu_i=0.2,
                        b_d=4.0, d_d=0.15, mu_d=0.2)


@dataclass(frozen=True)
class NominalModel:
    """The controller's own model of the vehicle (used for compensation, eq. (31))."""

    heave_inertia_kg: float = 63.0
    heave_damping_lin_nspm: float = 12.6
    heave_damping_quad_ns2pm2: float = 104.0
    net_buoyancy_n: float = 9.0
    yaw_inertia_kgm2: float = 3.6
    yaw_damping_lin_nmsprad: float = 0.56
    yaw_damping_quad_nms2prad2: float = 20.8


@dataclass(frozen=True)
class NlpidConfig:
    """
    Configuration of the NLPID law and of its baselines (NLPD, PID, PD).

    ``compensation`` is the full model compensation of eq. (31); without it,
    ``gravity_compensation`` adds only the net-buoyancy term g (the "PD with buoyancy
    compensation" of paper 002, Sec. 4.6).
    """

    depth: Union[AxisGains, LinearGains] = TABLE2_DEPTH
    yaw: Union[AxisGains, LinearGains] = DEFAULT_YAW
    model: NominalModel = NominalModel()
    compensation: bool = True
    gravity_compensation: bool = False
    max_force_n: float = 44.0
    max_torque_nm: float = 13.0
    integral_limit_depth_ms: float = 2.0
    integral_limit_yaw_rads: float = 2.0


@dataclass
class NlpidState:
    """Explicit state of the NLPID: the error integrals and the last step's terms."""

    integral_depth_ms: float = 0.0
    integral_yaw_rads: float = 0.0
    terms: Dict[str, float] = field(default_factory=dict)


def alpha_bound(model: NominalModel) -> float:
    r"""Return the largest alpha allowed by condition (44), :math:`\min_i D_i / M_i` (1/s)."""
    return min(model.heave_damping_lin_nspm / model.heave_inertia_kg,
               model.yaw_damping_lin_nmsprad / model.yaw_inertia_kgm2)


def _integrate(integral: float, e: float, dt: float, cmd_unsat: float, lim_cmd: float,
               lim_int: float, xp: Any) -> float:
    # Conditional integration: stop integrating while the command is saturated and the
    # error would drive it further into saturation (the command falls as e grows).
    held = ((cmd_unsat >= lim_cmd) & (e < 0.0)) | ((cmd_unsat <= -lim_cmd) & (e > 0.0))
    return xp.where(held, integral, xp.clip(integral + e * dt, -lim_int, lim_int))


class NlpidController:
    """
    NLPID law of paper 002 for depth and yaw (see module docstring).

    The integrals live in :attr:`state`; :meth:`step` is the only method that changes it.
    With :attr:`xp` set to :data:`~auv_sim.sde.ARRAY_MATH` and arrays of runs in the
    state and the estimate, :meth:`step` computes every run's command at once.
    """

    name = 'nlpid'

    def __init__(self, config: NlpidConfig | None = None) -> None:
        self.config = config or NlpidConfig()
        self.state = NlpidState()
        #: math namespace of :meth:`step` (SCALAR_MATH: floats; ARRAY_MATH: runs)
        self.xp: Any = SCALAR_MATH

    def reset(self) -> None:
        """Zero the integrals."""
        self.state = NlpidState()

    def step(self, est: VehicleState, ref: ReferenceSample, dt_s: float,
             gain: Optional[ObserverGain] = None) -> BodyWrench:
        """
        Return the body wrench command for one control step.

        Parameters
        ----------
        est : VehicleState
            Estimated state (depth, heave rate, yaw, yaw rate used).
        ref : ReferenceSample
            Reference and its first two derivatives.
        dt_s : float
            Time since the previous step (s), used by the integrals.
        gain : ObserverGain, optional
            The observer's gain (unused by this family; part of the law interface).

        """
        c, m, st, xp = self.config, self.config.model, self.state, self.xp
        # depth axis
        e_z = est.depth_m - ref.depth_m
        e_z_dot = est.heave_mps - ref.depth_rate_mps
        p_z, i_z, d_z = c.depth.feedback(e_z, st.integral_depth_ms, e_z_dot, xp)
        ff_z = m.net_buoyancy_n if c.gravity_compensation else 0.0
        if c.compensation:
            ff_z = (m.heave_inertia_kg * ref.depth_acc_mps2
                    + (m.heave_damping_lin_nspm + m.heave_damping_quad_ns2pm2
                       * abs(est.heave_mps)) * ref.depth_rate_mps + m.net_buoyancy_n)
        fz_unsat = ff_z - (p_z + i_z + d_z)
        # yaw axis
        e_y = wrap_angle(est.yaw_rad - ref.yaw_rad, xp)
        e_y_dot = est.yaw_rate_radps - ref.yaw_rate_radps
        p_y, i_y, d_y = c.yaw.feedback(e_y, st.integral_yaw_rads, e_y_dot, xp)
        ff_y = 0.0
        if c.compensation:
            ff_y = (m.yaw_inertia_kgm2 * ref.yaw_acc_radps2
                    + (m.yaw_damping_lin_nmsprad + m.yaw_damping_quad_nms2prad2
                       * abs(est.yaw_rate_radps)) * ref.yaw_rate_radps)
        tz_unsat = ff_y - (p_y + i_y + d_y)
        # integrals for the next step (rectangle rule, conditional integration)
        st.integral_depth_ms = _integrate(st.integral_depth_ms, e_z, dt_s, fz_unsat,
                                          c.max_force_n, c.integral_limit_depth_ms, xp)
        st.integral_yaw_rads = _integrate(st.integral_yaw_rads, e_y, dt_s, tz_unsat,
                                          c.max_torque_nm, c.integral_limit_yaw_rads, xp)
        st.terms = {'depth.p': p_z, 'depth.i': i_z, 'depth.d': d_z, 'depth.ff': ff_z,
                    'yaw.p': p_y, 'yaw.i': i_y, 'yaw.d': d_y, 'yaw.ff': ff_y,
                    'depth.error_m': e_z, 'yaw.error_rad': e_y}
        # positional: (force_x, force_y, force_z, torque_x, torque_y, torque_z)
        return BodyWrench(0.0, 0.0, xp.clip(fz_unsat, -c.max_force_n, c.max_force_n),
                          0.0, 0.0, xp.clip(tz_unsat, -c.max_torque_nm, c.max_torque_nm))

    def init_bumpless(self, est: VehicleState, ref: ReferenceSample,
                      command: BodyWrench) -> bool:
        """
        Set the integrals so that this law's next command equals ``command``.

        Used when the controller switches to this law: the I term is the only state, so
        it is chosen to make the command continuous (bisection on the monotone I term of
        each axis, within the integral limit; where the target is out of its reach the
        closest integral is taken and the remaining step is left to the blend).

        Returns
        -------
        bool
            True if both axes reach the target exactly (within 1e-9 N or N m).

        """
        saved = self.state
        self.state = NlpidState(saved.integral_depth_ms, saved.integral_yaw_rads)
        self.step(est, ref, 0.0)  # the P, D and feedforward terms now (dt 0: no integration)
        t = self.state.terms
        c = self.config
        ok = True
        integrals = []
        for axis, gains, target, limit in (
                ('depth', c.depth, command.force_z_n, c.integral_limit_depth_ms),
                ('yaw', c.yaw, command.torque_z_nm, c.integral_limit_yaw_rads)):
            needed = t[f'{axis}.ff'] - t[f'{axis}.p'] - t[f'{axis}.d'] - target
            value = _invert_integral(gains, needed, limit)
            ok = ok and abs(gains.feedback(0.0, value, 0.0)[1] - needed) < 1e-9
            integrals.append(value)
        self.state = NlpidState(integrals[0], integrals[1])
        return ok


def _invert_integral(gains: Union[AxisGains, LinearGains], target: float, limit: float
                     ) -> float:
    """Return the integral whose I term is ``target`` (clipped to +-limit; bisection)."""
    if limit <= 0.0:
        return 0.0

    def term(value: float) -> float:
        return gains.feedback(0.0, value, 0.0)[1]

    lo, hi = -limit, limit
    if target <= term(lo):
        return lo
    if target >= term(hi):
        return hi
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        if term(mid) < target:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def config_from_params(values: Mapping[str, object]) -> NlpidConfig:
    """Build an :class:`NlpidConfig` from the controller node's parameter values."""
    def axis(prefix: str) -> AxisGains:
        return AxisGains(**{k: float(values[f'nlpid.{prefix}.{k}'])  # type: ignore[arg-type]
                            for k in AxisGains.__dataclass_fields__})

    model = NominalModel(**{k: float(values[f'nominal.{k}'])  # type: ignore[arg-type]
                            for k in NominalModel.__dataclass_fields__})
    return NlpidConfig(depth=axis('depth'), yaw=axis('yaw'), model=model,
                       compensation=bool(values['nlpid.compensation']),
                       max_force_n=float(values['limits.max_force_n']),  # type: ignore
                       max_torque_nm=float(values['limits.max_torque_nm']),  # type: ignore
                       integral_limit_depth_ms=float(
                           values['nlpid.depth.integral_limit']),  # type: ignore[arg-type]
                       integral_limit_yaw_rads=float(
                           values['nlpid.yaw.integral_limit']))  # type: ignore[arg-type]

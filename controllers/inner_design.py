"""Design of the cascaded inner loop from the hover linearisation (python-control).

:func:`design_inner_loop` places the poles of every loop of
:class:`ptf_controllers.cascade.CascadeController` (attitude, velocity, position) for a
vehicle and analyses each one: crossover, bandwidth, margins and the step response.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Mapping

import numpy as np

from .params import VehicleParams

__all__ = ["LOOP_NAMES", "LoopAnalysis", "StepPrediction", "InnerLoopDesign", "design_inner_loop"]

#: Names of the analysed loops, in :meth:`InnerLoopDesign.summary` order.
LOOP_NAMES = ("roll", "pitch", "yaw", "vel_xy", "vel_z", "pos_xy", "pos_z")


# ---------------------------------------------------------------------------------------
# Design results
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class LoopAnalysis:
    """Frequency-domain figures of one loop of the linearised cascade.

    Attributes
    ----------
    name : str
        Loop name, one of :data:`LOOP_NAMES`.
    crossover : float
        Gain-crossover frequency of the loop transfer function, ``|L(j w)| = 1``
        [rad/s].
    bandwidth : float
        -3 dB bandwidth of the closed loop from the loop's reference to its output
        (attitude angle, velocity, or position without feed-forward) [rad/s].
    gain_margin_db : float
        Gain margin [dB]; ``inf`` when the phase never crosses -180 deg.
    phase_margin_deg : float
        Phase margin [deg].
    phase_crossover : float
        Frequency where the gain margin is measured [rad/s]; ``nan`` when none.
    """

    name: str
    crossover: float
    bandwidth: float
    gain_margin_db: float
    phase_margin_deg: float
    phase_crossover: float

    @property
    def crossover_hz(self) -> float:
        """Gain-crossover frequency [Hz]."""
        return self.crossover / (2.0 * math.pi)

    @property
    def bandwidth_hz(self) -> float:
        """Closed-loop -3 dB bandwidth [Hz]."""
        return self.bandwidth / (2.0 * math.pi)


@dataclass(frozen=True)
class StepPrediction:
    """Predicted response of one velocity component to a unit velocity-command step.

    Attributes
    ----------
    rise_time : float
        10 % to 90 % rise time [s].
    overshoot : float
        Peak overshoot above the final value [percent].
    settling_time : float
        Time after which the response stays within 2 % of the final value [s].
    peak : float
        Peak value [m/s] for a 1 m/s step.
    t : (K,) ndarray
        Sample times [s].
    v : (K,) ndarray
        Predicted velocity for a 1 m/s command step at t = 0 [m/s].
    """

    rise_time: float
    overshoot: float
    settling_time: float
    peak: float
    t: np.ndarray = field(repr=False)
    v: np.ndarray = field(repr=False)


@dataclass(frozen=True)
class InnerLoopDesign:
    """Gains of the cascaded inner loop and the analysis of its linearisation.

    Gain arrays are per body axis (x, y, z) for the attitude loop and per world axis
    (x, y, z) for the translational loops.

    Attributes
    ----------
    att_kp : (3,) ndarray
        Attitude (rotation-error) gain [N m / rad].
    att_kd : (3,) ndarray
        Body-rate gain [N m s / rad].
    att_ka : (3,) ndarray
        Gain on the estimated rotor-torque state (motor-lag compensation) [-];
        zeros when ``motor_tau == 0``.
    vel_kp : (3,) ndarray
        Velocity proportional gain [1/s] (desired acceleration per velocity error).
    vel_ki : (3,) ndarray
        Velocity integral gain [1/s^2].
    vel_setpoint_weight : float
        Setpoint weight ``b`` [-]: the command response is that of
        ``a = kp (b v_c - v) + ki integral(v_c - v)``, realised as the prefilter
        ``(b kp s + ki) / (kp s + ki)`` in front of a plain PI (see
        :class:`CascadeController`).
    pos_kp : (3,) ndarray
        Position proportional gain [1/s] (velocity command per position error).
    motor_tau : float
        Rotor time constant the design assumed [s].
    sample_time : float
        Controller period the analysis assumed (its zero-order hold is modelled as a
        delay of half a period) [s].
    targets : Mapping[str, float]
        Design targets: natural frequencies [rad/s], damping ratios [-] and the
        lag-pole location [rad/s].
    loops : Mapping[str, LoopAnalysis]
        Analysis of every loop, keyed by :data:`LOOP_NAMES`.
    step_xy, step_z : StepPrediction
        Predicted horizontal / vertical velocity response to a 1 m/s command step,
        from the full linear cascade (velocity loop around the closed attitude loop,
        rotor lag and sample-hold delay included).
    """

    att_kp: np.ndarray
    att_kd: np.ndarray
    att_ka: np.ndarray
    vel_kp: np.ndarray
    vel_ki: np.ndarray
    vel_setpoint_weight: float
    pos_kp: np.ndarray
    motor_tau: float
    sample_time: float
    targets: Mapping[str, float]
    loops: Mapping[str, LoopAnalysis]
    step_xy: StepPrediction
    step_z: StepPrediction

    @property
    def attitude_bandwidth(self) -> float:
        """Smaller of the roll and pitch closed-loop bandwidths [rad/s]."""
        return min(self.loops["roll"].bandwidth, self.loops["pitch"].bandwidth)

    @property
    def velocity_bandwidth(self) -> float:
        """Larger of the horizontal and vertical velocity closed-loop bandwidths [rad/s]."""
        return max(self.loops["vel_xy"].bandwidth, self.loops["vel_z"].bandwidth)

    @property
    def separation(self) -> float:
        """Time-scale separation, attitude over velocity bandwidth [-]."""
        return self.attitude_bandwidth / self.velocity_bandwidth

    def to_arrays(self) -> dict[str, np.ndarray]:
        """Every field as a flat mapping of numpy arrays (no Python objects).

        The form :func:`numpy.savez` stores and :func:`numpy.load` reads back with
        ``allow_pickle=False``; :meth:`from_arrays` inverts it bit for bit.

        Returns
        -------
        dict of str to ndarray
            ``att_kp`` ... ``pos_kp``: (3,) gains; ``vel_setpoint_weight``,
            ``motor_tau``, ``sample_time``: 0-d; ``targets.names`` / ``targets.values``:
            (T,) names and values in the mapping's order; ``loops.<field>``: (7,) one
            entry per loop of :data:`LOOP_NAMES` (``loops.name`` the names);
            ``step_xy.<field>``, ``step_z.<field>``: 0-d figures and the (K,) ``t``
            and ``v`` of the predicted step.
        """
        out: dict[str, np.ndarray] = {}
        for name in _GAIN_FIELDS:
            out[name] = np.array(getattr(self, name), dtype=float)
        for name in _SCALAR_FIELDS:
            out[name] = np.array(float(getattr(self, name)))
        out["targets.names"] = np.array(list(self.targets), dtype=str)
        out["targets.values"] = np.array([float(v) for v in self.targets.values()])
        order = list(self.loops)
        out["loops.name"] = np.array(order, dtype=str)
        for name in _LOOP_FIELDS:
            out[f"loops.{name}"] = np.array([float(getattr(self.loops[k], name)) for k in order])
        for key in ("step_xy", "step_z"):
            step = getattr(self, key)
            for name in _STEP_FIELDS:
                out[f"{key}.{name}"] = np.array(getattr(step, name), dtype=float)
        return out

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, np.ndarray]) -> InnerLoopDesign:
        """The design :meth:`to_arrays` was called on, from its arrays.

        Parameters
        ----------
        arrays : Mapping[str, ndarray]
            The output of :meth:`to_arrays` (or a file :func:`numpy.load` opened on
            it).

        Returns
        -------
        InnerLoopDesign
            Equal to the original in every field, to the last bit; arrays read-only.

        Raises
        ------
        KeyError, ValueError
            An entry is missing or has the wrong shape.
        """

        def scalar(key: str) -> float:
            a = np.asarray(arrays[key], dtype=float)
            if a.shape != ():
                raise ValueError(f"{key}: expected a scalar, got shape {a.shape}")
            return float(a)

        def vector(key: str, n: int | None = None) -> np.ndarray:
            a = np.asarray(arrays[key], dtype=float)
            if a.ndim != 1 or (n is not None and a.shape[0] != n):
                raise ValueError(f"{key}: expected shape ({n if n is not None else 'K'},), got {a.shape}")
            return _frozen(a)

        names = [str(n) for n in np.asarray(arrays["targets.names"]).tolist()]
        values = vector("targets.values", len(names))
        order = [str(n) for n in np.asarray(arrays["loops.name"]).tolist()]
        if sorted(order) != sorted(LOOP_NAMES):
            raise ValueError(f"loops.name: expected the loops {LOOP_NAMES}, got {order}")
        columns = {name: vector(f"loops.{name}", len(order)) for name in _LOOP_FIELDS}
        loops = {
            k: LoopAnalysis(name=k, **{name: float(columns[name][i]) for name in _LOOP_FIELDS})
            for i, k in enumerate(order)
        }
        steps = {}
        for key in ("step_xy", "step_z"):
            t, v = vector(f"{key}.t"), vector(f"{key}.v")
            if t.shape != v.shape:
                raise ValueError(f"{key}: t and v differ in length ({t.shape[0]} and {v.shape[0]})")
            steps[key] = StepPrediction(
                **{name: scalar(f"{key}.{name}") for name in _STEP_FIELDS if name not in ("t", "v")}, t=t, v=v
            )
        return cls(
            **{name: vector(name, 3) for name in _GAIN_FIELDS},
            **{name: scalar(name) for name in _SCALAR_FIELDS},
            targets=MappingProxyType({n: float(x) for n, x in zip(names, values)}),
            loops=MappingProxyType(loops),
            step_xy=steps["step_xy"],
            step_z=steps["step_z"],
        )

    def summary(self) -> str:
        """Multi-line, human-readable table of gains, loop figures and step prediction."""
        lines = ["Inner-loop gains (x, y, z):"]

        def vec(a: np.ndarray) -> str:
            return "(" + ", ".join(f"{v:.4g}" for v in a) + ")"

        lines += [
            f"  attitude kp   {vec(self.att_kp)} N m/rad",
            f"  attitude kd   {vec(self.att_kd)} N m s/rad",
            f"  lag comp. ka  {vec(self.att_ka)} -",
            f"  velocity kp   {vec(self.vel_kp)} 1/s   (setpoint weight "
            f"{self.vel_setpoint_weight:.3g})",
            f"  velocity ki   {vec(self.vel_ki)} 1/s^2",
            f"  position kp   {vec(self.pos_kp)} 1/s",
            f"  assumed motor tau {self.motor_tau * 1e3:.3g} ms, "
            f"controller period {self.sample_time * 1e3:.3g} ms",
            "",
            f"{'loop':8s} {'crossover':>18s} {'bandwidth -3 dB':>18s} {'GM':>9s} {'PM':>7s}",
        ]
        for name in LOOP_NAMES:
            lp = self.loops[name]
            lines.append(
                f"{name:8s} {lp.crossover:7.2f} rad/s {lp.crossover_hz:5.2f} Hz "
                f"{lp.bandwidth:7.2f} rad/s {lp.bandwidth_hz:5.2f} Hz "
                f"{lp.gain_margin_db:6.1f} dB {lp.phase_margin_deg:5.1f} deg"
            )
        lines.append(
            f"time-scale separation (attitude / velocity bandwidth): {self.separation:.2f}"
        )
        lines.append("")
        lines.append("Predicted response to a 1 m/s velocity-command step:")
        for label, sp in (("horizontal", self.step_xy), ("vertical", self.step_z)):
            lines.append(
                f"  {label:10s} rise (10-90 %) {sp.rise_time:.3f} s, overshoot "
                f"{sp.overshoot:.2f} %, settling (2 %) {sp.settling_time:.3f} s"
            )
        return "\n".join(lines)


#: The fields of :class:`InnerLoopDesign` by kind, as :meth:`InnerLoopDesign.to_arrays`
#: stores them.
_GAIN_FIELDS = ("att_kp", "att_kd", "att_ka", "vel_kp", "vel_ki", "pos_kp")
_SCALAR_FIELDS = ("vel_setpoint_weight", "motor_tau", "sample_time")
_LOOP_FIELDS = ("crossover", "bandwidth", "gain_margin_db", "phase_margin_deg", "phase_crossover")
_STEP_FIELDS = ("rise_time", "overshoot", "settling_time", "peak", "t", "v")


# ---------------------------------------------------------------------------------------
# Design
# ---------------------------------------------------------------------------------------


def _pair(wn: float, zeta: float) -> list[complex]:
    """Closed-loop pole pair of natural frequency ``wn`` [rad/s] and damping ``zeta``."""
    if zeta < 1.0:
        wd = wn * math.sqrt(1.0 - zeta * zeta)
        return [complex(-zeta * wn, wd), complex(-zeta * wn, -wd)]
    root = wn * math.sqrt(zeta * zeta - 1.0)
    return [complex(-zeta * wn + root, 0.0), complex(-zeta * wn - root, 0.0)]


def _check_zeta(name: str, zeta: float) -> None:
    if not zeta > 0:
        raise ValueError(f"{name} must be > 0, got {zeta}")
    if abs(zeta - 1.0) < 1e-6:
        # control.place (Tits-Yang) assigns a pole at most rank(B) = 1 times.
        raise ValueError(
            f"{name} = 1 asks for a repeated pole, which single-input pole placement "
            f"cannot assign; use e.g. 0.95 or 1.05"
        )


def design_inner_loop(
    params: VehicleParams,
    *,
    att_wn: float = 30.0,
    att_zeta: float = 0.8,
    yaw_wn: float = 6.0,
    yaw_zeta: float = 0.8,
    lag_pole: float | None = None,
    vel_wn: float = 3.0,
    vel_zeta: float = 0.8,
    vz_wn: float | None = None,
    vz_zeta: float | None = None,
    vel_setpoint_weight: float = 0.5,
    pos_wn: float = 1.0,
    sample_time: float = 0.001,
    step_duration: float = 5.0,
    step_samples: int = 5001,
) -> InnerLoopDesign:
    """Design the cascaded inner loop by pole placement on the hover linearisation.

    The linear model, the reasons for pole placement over LQR and the pole of every
    loop are in docs/inner_loop.md.

    Parameters
    ----------
    params : VehicleParams
        Vehicle parameters (mass, inertia, rotor lag).
    att_wn : float, optional
        Roll/pitch natural frequency [rad/s].
    att_zeta : float, optional
        Roll/pitch damping ratio [-] (not exactly 1).
    yaw_wn : float, optional
        Yaw natural frequency [rad/s]; yaw authority is a few percent of roll/pitch.
    yaw_zeta : float, optional
        Yaw damping ratio [-].
    lag_pole : float or None, optional
        Magnitude of the third attitude pole when ``motor_tau > 0`` [rad/s]; None puts
        it at ``2 / motor_tau``.
    vel_wn : float, optional
        Horizontal velocity-loop natural frequency [rad/s].
    vel_zeta : float, optional
        Horizontal velocity-loop damping ratio [-].
    vz_wn, vz_zeta : float or None, optional
        Vertical velocity-loop natural frequency [rad/s] and damping [-]; None copies
        the horizontal values.
    vel_setpoint_weight : float, optional
        ``b`` in ``a = kp (b v_c - v) + ki int(v_c - v)``, in [0, 1] (2-DOF PI). It
        shapes only the response to commands (margins and disturbance rejection are
        those of the plain PI).
        ``b = 1`` kicks the desired tilt by ``kp dv / g`` on a command step, which
        saturates the rotors for steps above a fraction of a m/s; 0.5 halves that kick
        while keeping most of the speed of response.
    pos_wn : float, optional
        Position-loop pole magnitude [rad/s] (keep it well below the velocity loop).
    sample_time : float, optional
        Controller period [s] used in the analysis; 0 for a continuous controller.
    step_duration : float, optional
        Length of the predicted step response [s].
    step_samples : int, optional
        Number of samples of the predicted step response.

    Returns
    -------
    InnerLoopDesign
        Gains, loop analysis and step prediction.

    Raises
    ------
    ValueError
        On a non-positive frequency, a damping ratio of exactly 1 or a setpoint weight
        outside [0, 1].
    """
    import control as ct  # heavy import (seconds): only when a design is asked for

    vz_wn = vel_wn if vz_wn is None else vz_wn
    vz_zeta = vel_zeta if vz_zeta is None else vz_zeta
    for name, value in (
        ("att_wn", att_wn), ("yaw_wn", yaw_wn), ("vel_wn", vel_wn), ("vz_wn", vz_wn),
        ("pos_wn", pos_wn), ("step_duration", step_duration),
    ):
        if not value > 0:
            raise ValueError(f"{name} must be > 0, got {value}")
    for name, value in (
        ("att_zeta", att_zeta), ("yaw_zeta", yaw_zeta), ("vel_zeta", vel_zeta),
        ("vz_zeta", vz_zeta),
    ):
        _check_zeta(name, value)
    if not 0.0 <= vel_setpoint_weight <= 1.0:
        raise ValueError(f"vel_setpoint_weight must be in [0, 1], got {vel_setpoint_weight}")
    if sample_time < 0:
        raise ValueError(f"sample_time must be >= 0 s, got {sample_time}")

    tau = float(params.motor_tau)
    inertia = params.inertia
    if tau > 0:
        p3 = 2.0 / tau if lag_pole is None else float(lag_pole)
        if not p3 > 0:
            raise ValueError(f"lag_pole must be > 0 rad/s, got {lag_pole}")
    else:
        p3 = float("nan")

    s = ct.tf("s")
    one = ct.tf([1.0], [1.0])
    lag = ct.tf([1.0], [tau, 1.0]) if tau > 0 else one
    if sample_time > 0:
        num, den = ct.pade(sample_time / 2.0, 1)
        hold = ct.tf(num, den)
    else:
        hold = one

    def reduce(sys: ct.TransferFunction) -> ct.TransferFunction:
        return ct.minreal(sys, verbose=False)

    def analyse(name: str, loop: ct.TransferFunction, closed: ct.TransferFunction) -> LoopAnalysis:
        gm, pm, _sm, wpc, wgc, _wms = ct.stability_margins(loop)
        gm_db = 20.0 * math.log10(gm) if np.isfinite(gm) and gm > 0 else float("inf")
        return LoopAnalysis(
            name=name,
            crossover=float(wgc),
            bandwidth=float(ct.bandwidth(closed)),
            gain_margin_db=float(gm_db),
            phase_margin_deg=float(pm),
            phase_crossover=float(wpc),
        )

    # --- attitude loops (roll, pitch, yaw) --------------------------------------------
    kp_att = np.zeros(3)
    kd_att = np.zeros(3)
    ka_att = np.zeros(3)
    loops: dict[str, LoopAnalysis] = {}
    att_closed: dict[str, ct.TransferFunction] = {}
    for axis, name in enumerate(("roll", "pitch", "yaw")):
        j = float(inertia[axis])
        wn, zeta = (yaw_wn, yaw_zeta) if name == "yaw" else (att_wn, att_zeta)
        if tau > 0:
            a = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0 / j], [0.0, 0.0, -1.0 / tau]])
            b = np.array([[0.0], [0.0], [1.0 / tau]])
            k = np.asarray(ct.place(a, b, _pair(wn, zeta) + [-p3])).ravel()
            kp_att[axis], kd_att[axis], ka_att[axis] = k
        else:
            a = np.array([[0.0, 1.0], [0.0, 0.0]])
            b = np.array([[0.0], [1.0 / j]])
            k = np.asarray(ct.place(a, b, _pair(wn, zeta))).ravel()
            kp_att[axis], kd_att[axis] = k
        # Controller: tau_cmd = -(kp + kd s) theta + kp theta_d - ka F tau_cmd, F the
        # controller's rotor model (no hold delay); plant: theta = F D tau_cmd / (J s^2).
        plant = lag * hold / (j * s * s)
        pre = 1 / (1 + ka_att[axis] * lag) if tau > 0 else one
        loop = reduce((kp_att[axis] + kd_att[axis] * s) * pre * plant)
        closed = reduce(kp_att[axis] * pre * plant / (1 + loop))
        loops[name] = analyse(name, loop, closed)
        att_closed[name] = closed

    # --- velocity loops -------------------------------------------------------------------
    kp_vel = np.zeros(3)
    ki_vel = np.zeros(3)
    a_v = np.array([[0.0, 0.0], [1.0, 0.0]])  # state (v, integral of v)
    b_v = np.array([[1.0], [0.0]])
    kxy = np.asarray(ct.place(a_v, b_v, _pair(vel_wn, vel_zeta))).ravel()
    kz = np.asarray(ct.place(a_v, b_v, _pair(vz_wn, vz_zeta))).ravel()
    kp_vel[:2], ki_vel[:2] = kxy[0], kxy[1]
    kp_vel[2], ki_vel[2] = kz[0], kz[1]

    bw = float(vel_setpoint_weight)
    # Horizontal: a_d -> theta_d = a_d / g -> theta (closed attitude loop) -> v' = g theta.
    # The slower of roll and pitch is the one analysed (they coincide when the gains
    # scale with inertia, as they do here).
    slow = "roll" if loops["roll"].bandwidth <= loops["pitch"].bandwidth else "pitch"
    plants = {"xy": att_closed[slow] / s, "z": lag * hold / s}
    vel_closed: dict[str, ct.TransferFunction] = {}
    steps: dict[str, StepPrediction] = {}
    t_grid = np.linspace(0.0, float(step_duration), int(step_samples))
    for key, axis in (("xy", 0), ("z", 2)):
        kp, ki = kp_vel[axis], ki_vel[axis]
        loop = reduce((kp + ki / s) * plants[key])
        # a = kp (b v_c - v) + ki/s (v_c - v)  =>  v/v_c = T (b kp s + ki) / (kp s + ki)
        closed = reduce(ct.feedback(loop, 1) * (bw * kp * s + ki) / (kp * s + ki))
        loops[f"vel_{key}"] = analyse(f"vel_{key}", loop, closed)
        vel_closed[key] = closed
        info = ct.step_info(closed, timepts=t_grid)
        resp = ct.step_response(closed, timepts=t_grid)
        steps[key] = StepPrediction(
            rise_time=float(info["RiseTime"]),
            overshoot=float(info["Overshoot"]),
            settling_time=float(info["SettlingTime"]),
            peak=float(info["Peak"]),
            t=_frozen(np.asarray(resp.time, dtype=float)),
            v=_frozen(np.asarray(resp.outputs, dtype=float).reshape(-1)),
        )

    # --- position loop --------------------------------------------------------------------
    k_pos = float(np.asarray(ct.place(np.zeros((1, 1)), np.ones((1, 1)), [-pos_wn])).ravel()[0])
    kp_pos = np.full(3, k_pos)
    for key in ("xy", "z"):
        loop = reduce(k_pos * vel_closed[key] / s)
        closed = reduce(ct.feedback(loop, 1))  # without the velocity feed-forward
        loops[f"pos_{key}"] = analyse(f"pos_{key}", loop, closed)

    targets = {
        "att_wn": float(att_wn), "att_zeta": float(att_zeta),
        "yaw_wn": float(yaw_wn), "yaw_zeta": float(yaw_zeta),
        "lag_pole": float(p3),
        "vel_wn": float(vel_wn), "vel_zeta": float(vel_zeta),
        "vz_wn": float(vz_wn), "vz_zeta": float(vz_zeta),
        "pos_wn": float(pos_wn),
    }
    return InnerLoopDesign(
        att_kp=_frozen(kp_att),
        att_kd=_frozen(kd_att),
        att_ka=_frozen(ka_att),
        vel_kp=_frozen(kp_vel),
        vel_ki=_frozen(ki_vel),
        vel_setpoint_weight=bw,
        pos_kp=_frozen(kp_pos),
        motor_tau=tau,
        sample_time=float(sample_time),
        targets=MappingProxyType(targets),
        loops=MappingProxyType({name: loops[name] for name in LOOP_NAMES}),
        step_xy=steps["xy"],
        step_z=steps["z"],
    )


def _frozen(a: np.ndarray) -> np.ndarray:
    """Read-only float copy of ``a``."""
    out = np.array(a, dtype=float)
    out.flags.writeable = False
    return out

"""Reference drivers: virtual professionals who drive the car at the limit, lap after lap.

No public professional telemetry exists, so these produce the built-in demonstrations and are
"the human" ProMoD is compared with: a different mechanism (no ProMP, no learned policy), a
preview steering model with human delays and noise (`drivers/_reference_kernels.py`) on a line
and a speed profile of the persona's own, within the actual car's envelope (`ReferenceDriver`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.signal import find_peaks

from promod._types import FloatArray
from promod.drivers import _reference_kernels as K
from promod.drivers._kernels import Specialised, kernel_line
from promod.drivers.baseline import identify_car
from promod.drivers.personas import Persona, get_persona
from promod.errors import ConfigError
from promod.lapsim.envelope import Envelope, envelope_from_vehicle
from promod.lapsim.qss import SpeedProfile, lap_time_estimate, speed_profile
from promod.lines import elastic_band, line_as_circuit, min_curvature_line
from promod.sim.driver import Observation
from promod.track import Circuit
from promod.vehicle import SingleTrack, VehicleParams
from promod.vehicle.protocol import VehicleModel

__all__ = ["Corner", "ReferenceDriver", "persona_envelope", "persona_line", "persona_profile"]

#: A speed minimum of the profile is a corner when it lies this far below both neighbouring maxima.
CORNER_PROMINENCE = 1.0  # m/s
#: The corner's exit point: where the speed has regained this share of the rise to the next maximum.
EXIT_SHARE = 0.4
#: Closest the lateral apex target may come to a track edge (car centre) [m].
EDGE_CLEARANCE = 0.3
#: Below this share of the car's lateral limit (at the line's curvature) the throttle is free;
#: above it the forward acceleration asked for is held within the car's combined limit
#: (superellipse of the envelope's accelerating exponent over the remaining share): full throttle
#: in a long fast corner at the limit pushes the car wide (Sochi turn 3).
THROTTLE_FREE_SHARE = 0.5
#: Up to this speed [m/s] the persona uses the car's whole lateral limit where it is the turning
#: circle at full lock (ay/v² within 3 % of its largest value there), not grip: a share of it
#: would make a hairpin that needs nearly full lock undriveable (Shanghai turn 14: κ 0.094 1/m).
LOCK_SPEED = 15.0
#: Practice (`ReferenceDriver(practice=...)`): cars per practice run and its fixed seed; a corner
#: where a car's sideslip exceeds PRACTICE_SLIDE [rad] (steady cornering at the limit needs about
#: 0.05) or it is PRACTICE_WIDE [m] off its line loses PRACTICE_STEP of its speed, down to
#: PRACTICE_FLOOR.
PRACTICE_CARS = 8
PRACTICE_SEED = 0
PRACTICE_SLIDE = 0.13
PRACTICE_WIDE = 1.5
PRACTICE_STEP = 0.02
PRACTICE_FLOOR = 0.9
#: Most a persona's apex shift may cost in a corner's QSS time (share of it); more: less shift.
APEX_SHIFT_COST = 0.006
#: Bending weight [m²] of the "shortest path" a persona blends in: an elastic band that is mostly
#: contraction (√(1e3) ≈ 30 m of stiffness). The pure contraction band (bending 0) has kinks at
#: its apexes that no car can follow (Spielberg: max |κ| 0.32 1/m, QSS +26 %).
SHORT_LINE_BENDING = 1.0e3
#: A lap's pace factor is normal with the persona's lap_pace_std, but at most this many std fast;
#: a corner's (corner_speed_std) at most CORNER_PACE_CAP std fast.
LAP_PACE_CAP = 1.5
CORNER_PACE_CAP = 1.0
_NOISE_BLOCK = 256  # control steps of motor noise drawn at a time per car


@dataclass(frozen=True, slots=True)
class Corner:
    """A corner of the persona's line (arc length s of the line, m).

    start, end : its domain (straight midpoints); brake, apex, exit : brake point (speed
    maximum before), apex (speed minimum), exit (speed regained by EXIT_SHARE); direction :
    +1 a left turn, -1 a right turn; apex_track_s : the apex as s on the circuit.
    """

    start: float
    end: float
    brake: float
    apex: float
    exit: float
    direction: int
    apex_track_s: float


def persona_envelope(envelope: Envelope, persona: Persona) -> Envelope:
    """The share of the car's envelope the persona uses.

    Lateral limit × `grip_use` (where it is grip, not the steering lock), braking ×
    `brake_use`; braking combines with cornering on a
    superellipse of exponent 1 + trail_braking·(p_b − 1), accelerating on 1 +
    throttle_exponent·(p_a − 1), p_b and p_a the envelope's own braking and accelerating
    exponents (what the car can do, `envelope_from_vehicle`).
    """
    p_brake = 1.0 + persona.trail_braking * (float(envelope.exponent) - 1.0)
    p_accel = 1.0 + persona.throttle_exponent * (float(envelope.accel_exponent) - 1.0)
    v, ay = envelope.v, envelope.ay_max
    # at low speed the limit is the turning circle at full lock (ay ∝ v²), not grip: a share of
    # it would make a hairpin that needs full lock undriveable, so that part is kept whole
    with np.errstate(divide="ignore", invalid="ignore"):
        k = np.where(v > 0.0, ay / v**2, np.inf)  # the curvature the limit allows at each speed
    low = v <= LOCK_SPEED
    ay_p = np.where(low & (k >= 0.97 * lock_curvature(envelope)), ay, ay * persona.grip_use)
    return replace(
        envelope, ay_max=ay_p, ax_min=envelope.ax_min * persona.brake_use, exponent=p_brake, exponent_accel=p_accel
    )


def lock_curvature(envelope: Envelope) -> float:
    """The tightest curvature [1/m] the envelope allows: the turning circle at full lock, read
    off its lowest speeds (up to LOCK_SPEED)."""
    v, ay = envelope.v, envelope.ay_max
    low = (v > 0.0) & (v <= LOCK_SPEED)
    return float(np.max(ay[low] / v[low] ** 2)) if low.any() else np.inf


def persona_profile(line: Circuit, envelope: Envelope, persona: Persona) -> SpeedProfile:
    """The persona's QSS speed profile on `line` (a line as a Circuit) within the car's
    `envelope` (`persona_envelope` of it)."""
    return lap_time_estimate(line, persona_envelope(envelope, persona))


def _speed_minima(v: FloatArray, ds: float) -> np.ndarray:
    """Indices of the profile's corner speed minima (periodic), ascending."""
    m = v.size
    tiled = np.concatenate([v, v, v])
    idx, _ = find_peaks(-tiled, prominence=CORNER_PROMINENCE, distance=max(int(20.0 / ds), 1))
    idx = idx[(idx >= m) & (idx < 2 * m)] - m
    return np.unique(idx)


def _find_corners(line: Circuit, profile: SpeedProfile, circuit: Circuit) -> list[Corner]:
    """Corners of the profile on the line: domains, brake, apex and exit points."""
    v, ds, length = profile.v, line.ds, line.length
    m = v.size
    apex = _speed_minima(v, ds)
    if apex.size == 0:
        return []
    nc = apex.size
    brake = np.empty(nc)
    exit_ = np.empty(nc)
    for c in range(nc):
        a = apex[c]
        prev = apex[c - 1] if nc > 1 else a - m
        if prev >= a:
            prev -= m
        seg = np.arange(prev + 1, a + 1)
        brake[c] = seg[np.argmax(v[seg % m])] * ds
    for c in range(nc):
        a = apex[c]
        nxt_brake = brake[(c + 1) % nc] / ds
        if nxt_brake <= a:
            nxt_brake += m
        seg = np.arange(a, int(nxt_brake) + 1)
        vs = v[seg % m]
        rise = vs.max() - v[a]
        k = np.flatnonzero(vs >= v[a] + EXIT_SHARE * rise)
        k_exit = k[0] if k.size else len(seg) // 2
        k_exit = min(k_exit, (len(seg) - 1) // 2 + 1)
        exit_[c] = (a + max(k_exit, 1)) * ds
    apex_s = apex * ds
    # unwrap: brake < apex < exit within one lap's ordering
    brake = np.where(brake > apex_s, brake - length, brake)
    exit_ = np.where(exit_ < apex_s, exit_ + length, exit_)
    corners = []
    for c in range(nc):
        prev_exit = exit_[c - 1] - (length if c == 0 else 0.0) if nc > 1 else exit_[c] - length
        nxt_brake = brake[(c + 1) % nc] + (length if c == nc - 1 else 0.0) if nc > 1 else brake[c] + length
        start = 0.5 * (prev_exit + brake[c])
        end = 0.5 * (exit_[c] + nxt_brake)
        seg = np.arange(int(np.floor(brake[c] / ds)), int(np.ceil(exit_[c] / ds)) + 1) % m
        direction = 1 if float(np.mean(line.curvature[seg])) >= 0.0 else -1
        x, y, _ = line.to_cartesian(apex_s[c], 0.0)
        s_track, _ = circuit.to_frenet(x, y)
        corners.append(
            Corner(
                float(start), float(end), float(brake[c]), float(apex_s[c]), float(exit_[c]), direction, float(s_track)
            )
        )
    return corners


def _knot_times(circuit: Circuit, n: FloatArray, envelope: Envelope, persona: Persona) -> tuple[FloatArray, FloatArray]:
    """Time [s] at which the persona's profile on line n passes each knot, and |κ| [1/m] there."""
    line = line_as_circuit(circuit, n)
    prof = persona_profile(line, envelope, persona)
    x, y, _ = circuit.to_cartesian(circuit.s, n)
    s_line, _ = line.to_frenet(x, y)
    t = np.interp(s_line, np.append(prof.s, line.length), np.append(prof.t, prof.lap_time))
    return t, np.abs(line.interp(line.curvature, s_line))


def _shift_apexes(
    circuit: Circuit, n: FloatArray, line: Circuit, corners: list[Corner], persona: Persona, envelope: Envelope
) -> FloatArray:
    """The line n (at the circuit's knots) with each corner's shape moved `apex_shift` m along s.

    The offsets move along the circuit's reference line, n(s − shift·w_c(s)) with w_c a raised
    cosine over the corner's domain, and clipped to the corridor. Where n changes fast (a hairpin
    seen from the reference line, where s is compressed on the inside) such a shift bends the
    line sharply, so a corner whose QSS time grows by more than APEX_SHIFT_COST, or whose
    tightest curvature grows by more than 2 % (a hairpin near full lock), gets half the shift,
    up to three times, then none. (Smoothing n over s would bend it there too: at Sochi a 4 m Gaussian
    on the minimum-curvature offsets raises the peak curvature from 0.041 to 0.072 1/m.)
    """
    shift = persona.apex_shift
    if shift == 0.0 or not corners:
        return n
    s, length = circuit.s, circuit.length
    x, y, _ = circuit.to_cartesian(s, n)
    s_line, _ = line.to_frenet(x, y)
    windows, spans = [], []
    for c in corners:
        d = s_line - c.apex
        d -= line.length * np.round(d / line.length)
        h1, h2 = c.apex - c.start, c.end - c.apex
        inside = (d > -h1) & (d < h2)
        h = np.where(d < 0.0, h1, h2)
        windows.append(np.where(inside, 0.5 * (1.0 + np.cos(np.pi * d / np.maximum(h, 1e-9))), 0.0))
        spans.append((int(np.argmin(np.where(d > -h1, d, np.inf))), int(np.argmax(np.where(d < h2, d, -np.inf)))))
    lo, hi = -circuit.w_right + persona.line_margin, circuit.w_left - persona.line_margin

    def corner_times(t: FloatArray) -> FloatArray:
        return np.array([(t[j] - t[i]) % (t[-1] + 1.0) if j >= i else t[j] + t[-1] - t[i] for i, j in spans])

    def corner_peaks(k: FloatArray) -> FloatArray:
        return np.array([k[wc > 0.0].max() for wc in windows])

    t0, k0 = _knot_times(circuit, n, envelope, persona)
    base, peak = corner_times(t0), corner_peaks(k0)
    amp = np.full(len(corners), float(shift))
    out = n
    for attempt in range(4):
        w = sum(a * wc for a, wc in zip(amp, windows, strict=True))
        out = np.clip(np.interp(s - w, s, n, period=length), lo, hi)
        t1, k1 = _knot_times(circuit, out, envelope, persona)
        # slower by more than the allowance, or tighter anywhere (a hairpin near full lock)
        worse = (corner_times(t1) > (1.0 + APEX_SHIFT_COST) * base) | (corner_peaks(k1) > 1.02 * peak)
        bad = worse & (amp != 0.0)
        if not bad.any():
            break
        amp[bad] = 0.0 if attempt >= 2 else 0.5 * amp[bad]
    return out


#: A driver's per-step record while recording: (run time [s], aims (B, 3), commands (B, 3)).
StepLog = list[tuple[float, FloatArray, FloatArray]]


def logged_at(log: StepLog, car: int, t: FloatArray, k: int) -> FloatArray:
    """Entry k (1: aims, 2: commands) of car `car` at run times t [s] from a driver's step log,
    shape (len(t), 3); every t must be one of the run's control steps."""
    if not log:
        raise ConfigError("nothing recorded: set record_aims = True before the run")
    times = np.array([entry[0] for entry in log])
    idx = np.clip(np.searchsorted(times, np.asarray(t) - 1e-9), 0, times.size - 1)
    if np.any(np.abs(times[idx] - t) > 1e-6):
        raise ConfigError("a time that is not one of the run's control steps")
    return np.stack([log[i][k][car] for i in idx])


def persona_line(circuit: Circuit, persona: Persona, envelope: Envelope) -> FloatArray:
    """The persona's line on `circuit` as offsets n at its knots [m]."""
    n = np.asarray(min_curvature_line(circuit, margin=persona.line_margin).n, dtype=float)
    if persona.shortest_path_blend > 0.0:
        short = np.asarray(elastic_band(circuit, margin=persona.line_margin, bending=SHORT_LINE_BENDING).n, dtype=float)
        n = (1.0 - persona.shortest_path_blend) * n + persona.shortest_path_blend * short
    if persona.apex_shift != 0.0:
        line = line_as_circuit(circuit, n)
        corners = _find_corners(line, persona_profile(line, envelope, persona), circuit)
        n = _shift_apexes(circuit, n, line, corners, persona, envelope)
    return n


class ReferenceDriver:
    """A virtual professional driving a batch of cars (a `StartingDriver`).

    A two-point preview steering model (Salvucci & Gray 2004) with an internal model of the car
    (its measured steering and pedal maps, `identify_car`) that bridges a sensory-motor delay
    and a neuromuscular lag, and signal-dependent motor noise, on targets of the persona's own:

    - line: the minimum-curvature line blended with a short line (an elastic band that is mostly
      contraction) and its corners moved along s (early or late apex) where that costs little;
    - speed: the quasi-steady-state profile on that line within the envelope of the actual car
      (`envelope_from_vehicle(params)`), of which the persona uses a share (lateral, braking) and
      a combined shape (trail braking, throttle while turning) of its own (`persona_envelope`);
    - practice: before its laps the persona drives a few practice laps and gives a little speed
      away in corners where a car slid or ran wide (`respect`), as a driver learns a new track;
    - each lap: per-corner brake-point and throttle-point shifts, lateral apex offsets (smooth in
      s) and corner and lap speed factors, drawn for every car and lap from the run's generator,
      and now and then a mistake (an early lift, a late brake and a late throttle, a missed apex).

    Because the targets come from the car's own envelope, a setup change moves lap times the
    physical way without retuning (`Setup(downforce_scale=0.8)` is slower).

    Parameters
    ----------
    persona : str or Persona
        A shipped persona (`persona_names()`), a `.toml` file of `Persona` fields, or one.
    params_or_model : VehicleParams or VehicleModel
        The car (params become `SingleTrack(params)`); its maps are identified on it once.
    circuit : Circuit
    envelope : Envelope or None
        The car's envelope; None: `envelope_from_vehicle(params)`. The persona's targets are
        shares of it.
    line_n : ndarray (M,) or None, m
        Use this line instead of the persona's own (offsets at the circuit's knots).
    practice : int
        Most practice runs (PRACTICE_CARS cars, one lap each) before driving; 0: none.

    Attributes
    ----------
    line_n : ndarray (M,), m
        The persona's line (simulate_laps starts the cars on it).
    speed_profile : SpeedProfile
        The persona's nominal speed profile on that line (no per-lap variation).
    reference_profile : SpeedProfile
        QSS on the persona's line with the full envelope: the lap-time yardstick.
    corners : list of Corner
    respect : ndarray (n_corners,)
        Speed factor per corner that practice left (1: the persona's full pace).
    """

    def __init__(
        self,
        persona: str | Persona,
        params_or_model: VehicleParams | VehicleModel,
        circuit: Circuit,
        *,
        envelope: Envelope | None = None,
        line_n: FloatArray | None = None,
        practice: int = 5,
    ) -> None:
        self.persona: Persona = get_persona(persona)
        p = self.persona
        if isinstance(params_or_model, VehicleParams):
            model = SingleTrack(params_or_model)
        else:
            model = params_or_model
        self.model = model
        self.circuit = circuit
        self.envelope = envelope if envelope is not None else envelope_from_vehicle(model.params)
        if line_n is None:
            n = persona_line(circuit, p, self.envelope)
        else:
            n = np.asarray(line_n, dtype=float)
            if n.shape != circuit.s.shape:
                raise ConfigError(f"line_n must have shape {circuit.s.shape} (the circuit's knots), got {n.shape}")
        self.line_n: FloatArray = n
        self.line: Circuit = line_as_circuit(circuit, n)
        self.target_envelope: Envelope = persona_envelope(self.envelope, p)
        self.speed_profile: SpeedProfile = lap_time_estimate(self.line, self.target_envelope)
        self.reference_profile: SpeedProfile = lap_time_estimate(self.line, self.envelope)
        self.corners: list[Corner] = _find_corners(self.line, self.speed_profile, circuit)
        top = float(min(self.envelope.top_speed, self.envelope.v[-1]))
        self.maps = identify_car(model, top_speed=top)
        fields = tuple(model.state_fields)
        self._cols = np.array([fields.index(f) for f in ("x", "y", "yaw", "vx", "vy", "r")], dtype=np.int64)
        self._gains = self._pack_gains(model)
        self._line = kernel_line(self.line)
        ce = self.envelope  # the car's own limits bound the throttle at the lateral acceleration it has
        self._env = np.ascontiguousarray(np.vstack([ce.v, ce.ay_max, ce.ax_max, ce.ax_min]), dtype=float)
        self._geo, self._dom, self._amp = self._corner_tables()
        self.respect: FloatArray = np.ones(len(self.corners))
        self._set_profile()
        self.practice_laps = 0
        if practice > 0 and self.corners:
            self._practice(practice)
        self.reset(1, rng=np.random.default_rng(0))

    def _set_profile(self) -> None:
        """The speed profile with each corner c driven as if its curvature were 1/respect[c]²
        times larger (respect < 1: slower there, braking and exit consistent by the QSS)."""
        line, ds, length = self.line, self.line.ds, self.line.length
        kappa = np.asarray(line.curvature, dtype=float)
        scale = np.ones_like(kappa)
        for c, r in enumerate(self.respect):
            if r >= 1.0:
                continue
            g = self._geo[c]
            u = (line.s - g[K.K_START]) % length
            w = np.zeros_like(u)
            inside = u < g[K.K_LEN]
            d = u[inside] - g[K.K_APEX]
            h = np.where(d < 0.0, g[K.K_APEX] - 0.5 * g[K.K_BRAKE], g[K.K_LEN] - g[K.K_APEX])
            w[inside] = np.where(np.abs(d) < h, 0.5 * (1.0 + np.cos(np.pi * d / h)), 0.0)
            scale += (1.0 / r**2 - 1.0) * w
        # respect never asks for more than full lock: where the line is near the turning circle
        # (a hairpin at walking pace) the corner is already as slow as it can be driven
        k_max = np.maximum(np.abs(kappa), 0.97 * lock_curvature(self.target_envelope))
        prof = speed_profile(
            np.sign(kappa) * np.minimum(np.abs(kappa) * scale, k_max), ds, self.target_envelope, closed=True
        )
        self.speed_profile = replace(prof, ay=prof.v**2 * kappa)
        if not hasattr(self, "_v_ref"):
            self._v_ref = np.ascontiguousarray(prof.v, dtype=float)
        else:
            self._v_ref[:] = prof.v  # in place: the kernel's arguments hold this array
        vb = np.array([prof.speed_at(cn.brake) for cn in self.corners])
        va = np.array([prof.speed_at(cn.apex) for cn in self.corners])
        self._brake_ratio = va**2 / np.maximum(vb**2 - va**2, 1e-6 * vb**2 + 1e-9)

    def _practice(self, runs: int) -> None:
        """Practice laps, as a driver learns a new track: a few cars drive one lap each; a
        corner where one slides (sideslip > PRACTICE_SLIDE), runs off the line by more than
        PRACTICE_WIDE or fails is given PRACTICE_STEP more respect (speed), up to `runs` times."""
        from promod.sim.rollout import simulate_laps

        for _ in range(runs):
            res = simulate_laps(
                self.model, self, self.circuit, batch=PRACTICE_CARS, laps=1, rng=np.random.default_rng(PRACTICE_SEED)
            )
            self.practice_laps += PRACTICE_CARS
            trouble = np.zeros(len(self.corners), dtype=bool)
            for car in res.laps:
                lap = car[0]
                tr = lap.trace
                if tr.x.size == 0:
                    continue
                s_line, e = self.line.to_frenet(tr.x, tr.y)
                bad = (np.abs(tr.sideslip) > PRACTICE_SLIDE) | (np.abs(e) > PRACTICE_WIDE)
                if not lap.completed:
                    bad[-1] = True
                idx = (s_line[bad] / self.line.ds).astype(np.int64) % self._dom.size
                c = self._dom[idx]
                trouble[c[c >= 0]] = True
            if not trouble.any():
                break
            self.respect[trouble] = np.maximum(self.respect[trouble] - PRACTICE_STEP, PRACTICE_FLOOR)
            self._set_profile()

    # ------------------------------------------------------------------ set-up
    def _pack_gains(self, model: VehicleModel) -> FloatArray:
        p = self.persona
        g = np.zeros(K.N_GAINS)
        g[K.G_T_NEAR], g[K.G_L_MIN], g[K.G_ZETA] = p.near_time, p.near_min, p.damping
        g[K.G_T_FAR], g[K.G_K_INT], g[K.G_INT_MAX] = p.far_time + p.neuromuscular_lag, p.integral_gain, 0.01
        g[K.G_K_YAW], g[K.G_T_SPEED] = p.yaw_gain, p.speed_preview + p.reaction_delay + p.neuromuscular_lag
        g[K.G_RATIO], g[K.G_MAX_STEER] = float(model.steering_ratio), float(model.max_steer)
        g[K.G_T_PRED] = p.predict_time + p.neuromuscular_lag
        g[K.G_SLIP_0], g[K.G_SLIP_1] = 0.12, 0.08
        g[K.G_WB] = float(model.wheelbase)
        g[K.G_LAG_STEER] = g[K.G_LAG_PEDAL] = p.neuromuscular_lag
        g[K.G_NOISE_STEER], g[K.G_NOISE_STEER_0], g[K.G_NOISE_PEDAL] = p.steer_noise, p.steer_noise_floor, p.pedal_noise
        g[K.G_THR_RATE], g[K.G_BRK_RELEASE] = p.throttle_rate, p.brake_release_rate
        g[K.G_T_YAW] = p.yaw_time
        g[K.G_CLAMP_R0] = THROTTLE_FREE_SHARE
        g[K.G_P_ACCEL] = self.envelope.accel_exponent
        g[K.G_P_BRAKE] = self.envelope.exponent
        return g

    def _corner_tables(self) -> tuple[FloatArray, np.ndarray, FloatArray]:
        """Per-corner geometry (local coordinates), the knot → corner map and apex limits."""
        line, corners = self.line, self.corners
        m, length = line.n_points, line.length
        nc = len(corners)
        geo = np.zeros((max(nc, 1), K.N_GEO))
        dom = np.full(m, -1, dtype=np.int64)
        # largest offset to the left (n > 0) and to the right of the apex, turn-in and exit bumps
        amp = np.zeros((max(nc, 1), 6))
        s = line.s
        for c, cn in enumerate(corners):
            start = cn.start % length
            span = cn.end - cn.start
            u = (s - start) % length
            dom[u < span] = c
            g = geo[c]
            g[K.K_START], g[K.K_LEN] = start, span
            g[K.K_BRAKE], g[K.K_APEX], g[K.K_EXIT] = cn.brake - cn.start, cn.apex - cn.start, cn.exit - cn.start
            a, lo_room, hi_room = g[K.K_APEX], g[K.K_APEX] - 1.0, span - g[K.K_APEX] - 1.0
            g[K.K_LAT_H1] = min(max(0.5 * (g[K.K_APEX] - g[K.K_BRAKE]), 15.0), 80.0, lo_room)
            g[K.K_LAT_H2] = min(max(0.6 * (g[K.K_EXIT] - a) + 10.0, 15.0), 80.0, hi_room)
            g[K.K_V_H1] = min(max(g[K.K_APEX] - g[K.K_BRAKE], 10.0), lo_room)
            g[K.K_V_H2] = min(max(0.5 * (g[K.K_EXIT] - a), 10.0), hi_room)  # the corner, not its straight
            # room for each offset: edge clearance over the bump, divided by the bump height; the
            # turn-in and exit bumps overlap the apex one, so each gets half of its room
            sel = u < span
            for j, (centre, h1, h2, share) in enumerate(
                (
                    (a, g[K.K_LAT_H1], g[K.K_LAT_H2], 1.0),
                    (g[K.K_BRAKE], g[K.K_BRAKE], a - g[K.K_BRAKE], 0.5),
                    (g[K.K_EXIT], g[K.K_EXIT] - a, span - g[K.K_EXIT], 0.5),
                )
            ):
                d = u[sel] - centre
                h = np.where(d < 0.0, h1, h2)
                w = np.where(np.abs(d) < h, 0.5 * (1.0 + np.cos(np.pi * d / np.maximum(h, 1e-9))), 0.0)
                big = w > 0.05
                left = line.w_left[sel][big] - EDGE_CLEARANCE  # line → left edge
                right = line.w_right[sel][big] - EDGE_CLEARANCE
                amp[c, 2 * j] = share * max(float(np.min(left / w[big])), 0.0) if big.any() else 0.0
                amp[c, 2 * j + 1] = share * max(float(np.min(right / w[big])), 0.0) if big.any() else 0.0
        return geo, dom, amp

    # ------------------------------------------------------------------ per-lap draws
    def _draw_lap(self, b: int, slot: int) -> None:
        """This car's next lap: per-corner offsets (and mistakes) into par[b, slot].

        Brake points vary about the persona's own but later only within the braking margin
        (a zone of length L braked at brake_use has room for (1/brake_use − 1)·L/2). Speed
        factors are normal, a whole lap's (at most LAP_PACE_CAP std fast) plus each corner's
        (at most CORNER_PACE_CAP std fast); a corner driven x slower is braked earlier by
        2x·L·v_apex²/(v_brake² − v_apex²), so that its deceleration stays the same.
        """
        p, gen, nc = self.persona, self._gens[b], len(self.corners)
        if nc == 0:
            return
        z = gen.standard_normal((nc, 4))
        z_line = gen.standard_normal((nc, 2)) if p.entry_std > 0.0 or p.exit_std > 0.0 else np.zeros((nc, 2))
        lap_pace = p.lap_pace_std * min(gen.standard_normal(), LAP_PACE_CAP)  # a good day, within reason
        mistake = gen.random(nc) < p.mistake_rate
        kind = gen.integers(0, 3, nc)
        size = gen.uniform(0.6, 1.2, nc)
        par = self._par[b, slot]
        geo, room = self._geo, 0.5 * (1.0 / p.brake_use - 1.0)
        for c in range(nc):
            g = geo[c]
            brake_zone = g[K.K_APEX] - g[K.K_BRAKE]
            exit_zone = g[K.K_EXIT] - g[K.K_APEX]
            late_room = room * brake_zone
            d_b = max(p.brake_point_std * z[c, 0], -late_room)
            d_t = p.throttle_point_std * z[c, 1]
            outward = p.apex_bias + p.apex_std * z[c, 2]
            vs = lap_pace + p.corner_speed_std * min(z[c, 3], CORNER_PACE_CAP)
            if mistake[c]:
                if kind[c] == 0:  # early lift: off the throttle and onto the brakes early
                    d_b += p.early_lift * size[c]
                elif kind[c] == 1:  # late brake, then late on the throttle
                    d_b = -late_room
                    d_t -= p.late_throttle * size[c]
                else:  # missed apex: wide, and a little slower
                    outward += p.missed_apex * size[c]
                    vs -= 0.01 * size[c]
            d_b += -2.0 * vs * brake_zone * self._brake_ratio[c]  # slower corner: brake earlier
            # keep the warp monotone: shifted points stay well inside their segments
            d_b = min(max(d_b, -0.4 * brake_zone), 0.6 * g[K.K_BRAKE])
            d_t = min(max(d_t, -0.6 * (g[K.K_LEN] - g[K.K_EXIT])), 0.4 * exit_zone)
            n_apex = -self.corners[c].direction * outward  # outward is −n in a left turn
            n_apex = min(max(n_apex, -self._amp[c, 1]), self._amp[c, 0])
            n_entry = min(max(p.entry_std * z_line[c, 0], -self._amp[c, 3]), self._amp[c, 2])
            n_exit = min(max(p.exit_std * z_line[c, 1], -self._amp[c, 5]), self._amp[c, 4])
            par[c, K.F_APEX], par[c, K.F_BRAKE], par[c, K.F_THROTTLE], par[c, K.F_VSCALE] = n_apex, d_b, d_t, vs
            par[c, K.F_ENTRY], par[c, K.F_EXIT_N] = n_entry, n_exit

    def _refill_noise(self) -> None:
        for b, gen in enumerate(self._gens):
            self._noise[:, b, :] = gen.standard_normal((_NOISE_BLOCK, 3))
        self._k_noise = 0

    # ------------------------------------------------------------------ Driver protocol
    def reset(self, batch: int, *, rng: np.random.Generator) -> None:
        """Start a run of `batch` cars: each car gets its own stream from `rng` (lap draws, noise)."""
        batch = int(batch)
        self._batch = batch
        self._gens = _spawn(rng, batch)
        nc = max(len(self.corners), 1)
        self._par = np.zeros((batch, 2, nc, K.N_FIELDS))
        for b in range(batch):
            self._draw_lap(b, 0)
            self._draw_lap(b, 1)
        self._next_lap = np.full(batch, 2, dtype=np.int64)
        self._noise = np.empty((_NOISE_BLOCK, batch, 3))
        self._refill_noise()
        self._s_line = np.zeros(batch)
        self._prog = np.zeros(batch)
        self._e_int = np.zeros(batch)
        self._init = np.zeros(batch, dtype=np.int64)
        self._cmd = np.zeros((batch, 3))
        self._nz = np.zeros((batch, 3))
        self._buf = np.zeros((batch, K.N_BUF, K.N_CHANNELS))
        self._pos = np.zeros(1, dtype=np.int64)
        self._out = np.zeros((batch, 3))
        self._t_prev = None
        self._set_dt(0.01)  # until the second call measures the control period
        self._corners = K.Corners(self._dom, self._geo, self._par)
        self._act = Specialised(K.act_batch)
        self._aim = np.full((batch, 3), np.nan)
        self._aim_log: StepLog = []
        self._kick = np.zeros(batch)
        self._pedal_kick = np.zeros(batch)
        self._applied = np.zeros((batch, 3))
        if self.disturbance > 0.0:  # its own stream: without a disturbance the run is unchanged
            self._kick_rng = np.random.default_rng(rng.integers(0, 2**63 - 1))
        if self.pedal_disturbance > 0.0:
            self._pedal_rng = np.random.default_rng(rng.integers(0, 2**63 - 1))
        self._mem = K.Memory(
            self._s_line, self._prog, self._e_int, self._init, self._cmd, self._nz, self._buf, self._pos
        )

    #: Keep where every car aimed and what it commanded at every step (`aims`, `commands`): the
    #: targets a demonstration lap was driven to and the driver's own inputs, what the policy
    #: learns from.
    record_aims: bool = False
    #: Steering-wheel disturbance [rad, std] added to every car's steering (a kick through the
    #: wheel, an Ornstein-Uhlenbeck process of correlation time `disturbance_time` [s]). The
    #: driver does not command it; it corrects what it does to the car. Recording the
    #: commands under it gives a policy the corrections that pure imitation lacks (DART,
    #: Laskey et al. 2017). 0: none.
    disturbance: float = 0.0
    disturbance_time: float = 0.3
    #: Pedal disturbance [std of a relative gain]: the car gets throttle·(1 + k) and brake·(1 − k)
    #: (k of the same correlation time), so it arrives a little too fast or too slow and the
    #: driver's speed corrections become labels too. 0: none.
    pedal_disturbance: float = 0.0

    def aims(self, car: int, t: FloatArray) -> FloatArray:
        """Where car `car` aimed at run times t [s] (its act calls), shape (len(t), 3): x, y [m]
        and speed [m/s] of this lap's target at the car's place; needs `record_aims` set before
        the run."""
        return logged_at(self._aim_log, car, t, 1)

    def commands(self, car: int, t: FloatArray) -> FloatArray:
        """The driver's own commands (B, 3 inputs without the disturbance) at run times t."""
        return logged_at(self._aim_log, car, t, 2)

    def _set_dt(self, dt: float) -> None:
        self._dt = dt
        p = self.persona
        self._gains[K.G_DELAY_STEPS] = float(round(p.reaction_delay / dt))
        self._gains[K.G_NOISE_A] = float(np.exp(-dt / p.noise_time))

    def act(self, obs: Observation) -> FloatArray:
        """Inputs (B, 3) for every car; the returned buffer is reused at the next call."""
        t, tp = obs.t, self._t_prev
        if tp is None or t <= tp:  # a new run (or a check's replay): locate the cars afresh
            self._init[:] = 0
            self._e_int[:] = 0.0
        elif abs((t - tp) - self._dt) > 1e-9:
            self._set_dt(t - tp)
        self._t_prev = t
        if self._k_noise >= _NOISE_BLOCK:
            self._refill_noise()
        noise = self._noise[self._k_noise]
        self._k_noise += 1
        self._act(
            obs.state,
            self._dt,
            self._cols,
            self._line,
            self.maps.kernel,
            self._v_ref,
            self._env,
            self._corners,
            self._gains,
            noise,
            self._mem,
            self._out,
            self._aim,
        )
        if self.record_aims:
            self._aim_log.append((float(t), self._aim.copy(), self._out.copy()))
        # a car that has started lap k needs lap k + 1 drawn (corners ahead switch to it)
        lap = np.floor(self._prog / self.line.length).astype(np.int64)
        due = lap + 1 >= self._next_lap
        if due.any():
            for b in np.flatnonzero(due):
                self._draw_lap(int(b), int(self._next_lap[b] % 2))
                self._next_lap[b] += 1
        if self.disturbance <= 0.0 and self.pedal_disturbance <= 0.0:
            return self._out
        a = self._dt / self.disturbance_time
        out = self._applied
        out[:] = self._out
        if self.disturbance > 0.0:
            _ou_step(self._kick, a, self.disturbance, self._kick_rng)
            out[:, 0] += self._kick
        if self.pedal_disturbance > 0.0:
            k = _ou_step(self._pedal_kick, a, self.pedal_disturbance, self._pedal_rng)
            out[:, 1] = np.clip(out[:, 1] * (1.0 + k), 0.0, 1.0)
            out[:, 2] = np.clip(out[:, 2] * (1.0 - k), 0.0, 1.0)
        return out


def _ou_step(x: FloatArray, a: float, std: float, gen: np.random.Generator) -> FloatArray:
    """One step of an Ornstein-Uhlenbeck process of stationary std `std`, in place: a = dt/τ."""
    x += -a * x + std * np.sqrt(2.0 * a) * gen.standard_normal(x.size)
    return x


def _spawn(rng: np.random.Generator, n: int) -> list[np.random.Generator]:
    """n independent child generators of rng (car b's stream does not depend on the batch size)."""
    try:
        return rng.spawn(n)
    except (AttributeError, TypeError, ValueError):  # a generator without a seed sequence
        seeds = rng.integers(0, 2**63 - 1, size=n)
        return [np.random.default_rng(int(s)) for s in seeds]

"""The haptic probe of the paper's Fig. 2: swing, approach, normal ramp (b1), tangential ramp (b2), retract.

The label is μ_F = |F_T| / F_z (world horizontal / vertical components of the contact force measured by the
F/T): the largest value reached before slip onset, or the maximum tested if the foothold held. Slip is
detected from the tracked foot markers, not from the joint encoders, whose gear backlash misplaces the foot
by about a millimetre.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numba
import numpy as np

from contract.leg import FOOT_RADIUS, marker_centroid
from contract.probemaths import (
    REFERENCE_NS,
    REST_REFERENCE_NS,
    SLIDE_HISTORY_NS,
    Outcome,
    ProbeProtocol,
    find_slip,
    force_ratio,
    lift_direction,
    onset_mu,
    peak_mu,
    peak_window,
    push_direction,
    smoothing_frames,
)
from logformat.messages.probe_pb2 import ForceCommand, ProbeEvent, ProbeOutcome, ProbePhase
from logformat.rows import Rows
from logformat.topics import OUTCOMES
from logformat.writer import Recorder
from rig.control import FootController
from rig.forcetorque.base import STATUS_SATURATED, WrenchSample
from rig.rig import Observation, Rig
from rig.update import FORCE_OVER, JOINT_OUTSIDE, READING, READING_NEW, Bounds, force_command, sense

__all__ = ["ProbeAbort", "ProbeResult", "Prober"]

log = logging.getLogger(__name__)


_NO_FORCE = np.zeros(0)
_NO_READING = np.zeros(3)


@numba.njit(cache=True)
def _within(q: np.ndarray, low: np.ndarray, high: np.ndarray, force: np.ndarray, limit_sq: float) -> bool:
    """Every joint inside [low, high] and, unless `force` is empty, |force|² at most `limit_sq`."""
    for i in range(len(q)):
        if q[i] < low[i] or q[i] > high[i]:
            return False
    return len(force) == 0 or force[0] * force[0] + force[1] * force[1] + force[2] * force[2] <= limit_sq


class ProbeAbort(Exception):
    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


@dataclass
class ProbeResult:
    probe_id: int
    foothold_id: str
    target: np.ndarray  # x, y (terrain frame), z of the surface where contact was made
    outcome: Outcome  # slipped, held, slipped_normal, aborted
    mu_f: float = float("nan")
    slip_direction: float = float("nan")
    held: bool = False
    reason: str = ""
    t_start_ns: int = 0
    t_end_ns: int = 0
    mu_trace: list[float] = field(default_factory=list, repr=False)
    dir_trace: list[float] = field(default_factory=list, repr=False)  # direction of F_T the foot applies, rad
    t_trace: list[int] = field(default_factory=list, repr=False)  # times of the trace samples, ns
    retract_force_max: float = 0.0  # largest |F| measured while retracting, N (after the takeover)
    slip_impact_force_max: float = 0.0  # largest |F| in the retract's takeover: the slip's own momentum landing


class _Track:
    """The latest complete tracker frames as arrays: stamps (ns) and the markers' centroids, appended one at a
    time, the oldest let go once more than `keep_ns` older than the newest (what the slip test reads, and the
    settle's frames)."""

    def __init__(self, keep_ns: float, capacity: int = 1024) -> None:
        self.keep_ns = keep_ns
        self._t = np.zeros(capacity, dtype=np.int64)
        self._xy = np.zeros((capacity, 3))
        self._lo = self._hi = 0

    def newest(self) -> int:
        """The newest frame's stamp, or -1 before the first."""
        return int(self._t[self._hi - 1]) if self._hi > self._lo else -1

    def append(self, t_ns: int, centroid: np.ndarray) -> None:
        """A frame; one stamped before the newest (a datagram overtaken on the way) is not: the slip test reads
        the frames in stamp order."""
        if t_ns < self.newest():
            return
        if self._hi == len(self._t):  # full: keep what is held, in front, in an array as large as needed
            n = self._hi - self._lo
            t, xy = self._t, self._xy
            if 2 * n > len(t):
                self._t, self._xy = np.zeros(2 * len(t), dtype=np.int64), np.zeros((2 * len(t), 3))
            self._t[:n], self._xy[:n] = t[self._lo:self._hi], xy[self._lo:self._hi]
            self._lo, self._hi = 0, n
        self._t[self._hi], self._xy[self._hi] = t_ns, centroid
        self._hi += 1
        while t_ns - self._t[self._lo] > self.keep_ns:
            self._lo += 1

    def between(self, start_ns: int, end_ns: int | None, after: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """(stamps, centroids) of the frames from `start_ns` (after it, with `after`) to `end_ns` (None: the
        newest), both included: views, valid until the next append."""
        t = self._t[self._lo:self._hi]
        a = int(np.searchsorted(t, start_ns, side="right" if after else "left"))
        b = len(t) if end_ns is None else int(np.searchsorted(t, end_ns, side="right"))
        return t[a:b], self._xy[self._lo + a:self._lo + b]


class Prober:
    def __init__(self, rig: Rig, protocol: ProbeProtocol | None = None, probes_before: int = 0) -> None:
        """`probes_before`: probes already in the log (an incline experiment's earlier angles): the ids go on
        from there, so every probe of a log has its own."""
        self.rig = rig
        self.p = protocol or ProbeProtocol()
        self.ctl = FootController(rig.kinematics, period=rig.period)
        self.obs: Observation | None = None
        self._contact_at: tuple[Observation | None, np.ndarray] = (None, np.zeros(3))
        self._rows_of: Recorder | None = None
        self._force_rows: Rows | None = None
        kin = rig.kinematics
        self.joint_ranges = kin.joint_ranges
        m = self.p.joint_limit_margin_rad
        self._q_low = self.joint_ranges[:, 0] + m
        self._q_high = self.joint_ranges[:, 1] - m
        self._force_limit_sq = self.p.force_limit_n ** 2
        _within(self._q_low, self._q_low, self._q_high, _NO_FORCE, 0.0)  # compiled (or loaded) now, not in a loop
        self._bounds = Bounds(kin, self._q_low, self._q_high, self.p.force_limit_n)  # `rig.update.sense`'s
        self._sensed: Observation | None = None  # the latest observation `_sense` read
        self._broken = 0  # and the bounds it broke
        self._force_gains = self.ctl.gains(None, force=True, measured=True)
        self._can_timeout_ns = int(self.p.can_timeout_s * 1e9)
        self.current_phase = ProbePhase.SWING
        self._probe = probes_before
        self._last_ft_t = 0  # time of the latest F/T record, ns
        self._last_track_t = 0  # time of the latest frame with every marker visible, ns
        self._ft_lost_at_start = 0
        self._frames = _Track(self.p.settle_s * 1e9 + SLIDE_HISTORY_NS)  # the latest complete frames' centroids
        self._tested_ns = 0  # stamp of the newest frame the slip test has read
        self._t_contact = 0  # ns: the settle's frames, from here to the normal ramp, give the stream's noise
        # frames in the slip test's trailing mean, the normal ramp's and the tangential's against their
        # references (contract.probemaths.smoothing_frames), and the current phase's
        self._smoothing, self._n = (1, 1), 1
        self._slip_stamp = 0  # ns: when the foot was where the slip test saw it slid
        self._phase_start = 0  # ns: the ramp's phase began then
        self._reference: tuple[np.ndarray, int] | None = None  # sum and count of the phase's reference frames
        self._rested = False  # the reference is the frames before the phase (slide_reference)
        self._retract_measured_from = 0  # ns: the retract's force bound holds from here on

    # -- one probe ---------------------------------------------------------------------------
    def probe(self, x: float, y: float, surface_z: float | None = None, foothold_id: str = "") -> ProbeResult:
        self._probe += 1
        res = ProbeResult(self._probe, foothold_id or f"p{self._probe}", np.array([x, y, np.nan]), Outcome.ABORTED)
        res.t_start_ns = self.rig.clock.now_ns()
        self._last_ft_t = self._last_track_t = res.t_start_ns  # streams must keep arriving from now on
        self._ft_lost_at_start = self.rig.ft.lost
        self.current_phase = ProbePhase.SWING
        self._event(ProbeEvent.PROBE_START, ProbePhase.SWING, res)
        try:
            self._ensure_enabled()
            hover = (surface_z + FOOT_RADIUS + self.p.approach_clearance_m) if surface_z is not None \
                else self.p.hover_height_m
            self._phase(ProbePhase.SWING, res)
            here = self._foot()
            safe = min(max(here[2], hover) + self.p.swing_lift_m, self.p.hover_height_m + 0.04)
            self._swing(np.array([here[0], here[1], safe]), lift_off=True)
            for waypoint in ((x, y, safe), (x, y, hover)):  # across, down
                self._swing(np.array(waypoint))
            self._phase(ProbePhase.APPROACH, res)
            res.target[2] = self._approach(np.array([x, y, hover])) - FOOT_RADIUS
            self._event(ProbeEvent.CONTACT, ProbePhase.APPROACH, res)
            self._t_contact = self.rig.clock.now_ns()
            self._settle(res)
            self._phase(ProbePhase.NORMAL_RAMP, res)
            if self._normal_ramp(res):
                self._phase(ProbePhase.TANGENTIAL_RAMP, res)
                self._tangential_ramp(res)
            self._phase(ProbePhase.RETRACT, res)
            self._retract(hover, res)
        except ProbeAbort as abort:
            reason = f"{ProbePhase.Name(self.current_phase).lower()}: {abort.reason}"
            # a fault while retracting does not undo the measurement the probe already made
            measured = self.current_phase == ProbePhase.RETRACT and res.outcome != Outcome.ABORTED
            res.outcome, res.reason = (res.outcome if measured else Outcome.ABORTED), reason
            log.warning("probe %d at (%.3f, %.3f) aborted: %s", res.probe_id, x, y, res.reason)
            self._event(ProbeEvent.ABORT, ProbePhase.DONE, res)
            self.rig.disable()
        res.t_end_ns = self.rig.clock.now_ns()
        self._event(ProbeEvent.RESULT, ProbePhase.DONE, res)
        return res

    def hold(self, done: Callable[[], bool]) -> int:
        """Tick the rig on its last commands (after a probe: the foot held at its retract height) until
        `done()`; the ticks taken. What a rig on the wall clock does while its next move is computed."""
        ticks = 0
        while not done():
            self._tick(check=False)
            ticks += 1
        return ticks

    # -- phases ------------------------------------------------------------------------------
    def _swing(self, target: np.ndarray, lift_off: bool = False) -> None:
        """Straight line in Cartesian space (`Rig.move_foot`), at the swing speed, its safety checked each tick.

        `lift_off`: the straight lift that starts a probe. After an abort the disabled leg may have come
        to rest wedged against the terrain, loading the sensor beyond the force limit; lifting away is
        what frees it, so the force limit applies at the end of this segment, not along it."""
        kin = self.rig.kinematics
        q = self._obs().q
        q_end = kin.inverse(target, q)
        if not np.allclose(kin.foot_position(q_end), target, atol=1e-3):
            raise ProbeAbort(f"target {np.round(target, 3)} is out of the leg's reach")
        self._check_joint_limits(q_end)
        n = max(1, int(np.abs(q_end - q).max() / self.p.swing_speed_rad_s / self.rig.period))
        self.rig.move_foot(target, n, q, lambda: self._safety(self._tick(check=False), force=not lift_off))
        for _ in range(int(0.05 / self.rig.period)):  # settle
            self._tick()

    def _approach(self, start: np.ndarray) -> float:
        """Descend at approach speed until the F/T sees contact; returns the foot centre height then."""
        self.ctl.reset()
        depth, step = 0.0, self.p.approach_speed_m_s * self.rig.period
        while depth < self.p.max_approach_m:
            depth += step
            target = start - np.array([0.0, 0.0, depth])
            obs = self._obs()
            self.rig.drives.set_torques(self.ctl.torques(obs.q, obs.qd, target))
            obs = self._tick()
            f = self._contact(obs)
            if f[2] > self.p.contact_threshold_n:
                return float(self.rig.kinematics.foot_position(obs.q)[2])
        raise ProbeAbort(f"no contact within {self.p.max_approach_m} m of descent")

    def _settle(self, res: ProbeResult) -> None:
        """Hold the contact force a moment: the impact makes the ball bounce for tens of ms, and on a slope
        each bounce lands it a little further downhill, which is not the foothold giving way."""
        for _ in range(int(self.p.settle_s / self.rig.period)):
            self._safety(self._force_tick(np.array([0.0, 0.0, -self.p.contact_threshold_n]), res))

    def _normal_ramp(self, res: ProbeResult) -> bool:
        """b1: F_z up to F_zmax with zero tangential force. False if the foot slipped already.
"""
        self._tracked(noise_since=self._t_contact)
        fz = self.p.contact_threshold_n
        t = 0.0
        while fz < self.p.fz_max_n or t < 0.1:
            fz = min(self.p.fz_max_n, fz + self.p.normal_ramp_n_per_s * self.rig.period)
            obs = self._force_tick(np.array([0.0, 0.0, -fz]), res)
            t += self.rig.period
            slip = self._slipped(obs)
            if slip is None:
                self._safety(obs)
            else:  # the foothold gave way before any tangential load: no margin at all
                res.outcome, res.mu_f, res.slip_direction = Outcome.SLIPPED_NORMAL, 0.0, slip
                self._event(ProbeEvent.SLIP, ProbePhase.NORMAL_RAMP, res)
                return False
            if t > self.p.phase_timeout_s:
                raise ProbeAbort("normal ramp timed out")
        return True

    def _tangential_ramp(self, res: ProbeResult) -> None:
        """b2: |F_T| rises while its direction turns, until slip or the maximum tested μ."""
        self._tracked(rested=True)
        fz = self.p.fz_max_n
        t = 0.0
        forces: list[np.ndarray] = []  # the contact force of each tick: the traces of μ and direction, at the end
        try:
            while True:
                t += self.rig.period
                mu_cmd = min(self.p.max_mu, self.p.tangential_ramp_per_s * t)
                phi = self.p.start_direction_rad + 2 * math.pi * self.p.rotation_hz * t
                ft = mu_cmd * fz
                obs = self._force_tick(np.array([ft * math.cos(phi), ft * math.sin(phi), -fz]), res)
                forces.append(self._contact(obs))
                res.t_trace.append(obs.t_ns)
                slip = self._slipped(obs)
                if slip is None:
                    self._safety(obs)
                else:
                    self._traces(res, forces)
                    res.outcome, res.mu_f, res.slip_direction = Outcome.SLIPPED, self._onset_mu(res, slip), slip
                    self._event(ProbeEvent.SLIP, ProbePhase.TANGENTIAL_RAMP, res)
                    return
                if mu_cmd >= self.p.max_mu and t > self.p.tangential_ramp_s:
                    self._traces(res, forces)
                    res.outcome, res.mu_f, res.held, res.slip_direction = Outcome.HELD, \
                        self._peak_mu(res.mu_trace), True, float(phi)
                    return
                if t > self.p.phase_timeout_s:
                    raise ProbeAbort("tangential ramp timed out")
        except BaseException:  # an abort (or Ctrl-C) keeps what the ramp measured
            self._traces(res, forces)
            raise

    def _traces(self, res: ProbeResult, forces: list[np.ndarray]) -> None:
        """The ramp's μ and push direction per tick from its contact forces, all at once: the same values as one a
        tick. While the foot slides the normal force collapses and the ratio means nothing: NaN."""
        f = np.array(forces).reshape(-1, 3)
        res.mu_trace = force_ratio(f, self.p.loaded_n).tolist()
        res.dir_trace = push_direction(f).tolist()

    def _retract(self, hover: float, res: ProbeResult) -> None:
        """Unload in force control, then lift the foot off along the contact normal and up to the swing height,
        in force control too: the force the foot may apply is bounded (2 F_zmax by default). A foot that slid
        into a groove is wedged between two flanks; lifting it straight up on the position loops pulled
        166-275 N there, ten times F_zmax. Along the normal, under the bound, it comes out or the probe stops."""
        bound = self.p.retract_bound_n
        self.ctl.reset()
        self._retract_measured_from = self._obs().t_ns + int(self.p.retract_takeover_s * 1e9)
        normal = lift_direction(self._contact(self._obs()), self.p.contact_threshold_n)
        # Unload by holding the foot where it is, on a bounded stiffness: pressed on the ground, that leaves
        # no force; sliding or bouncing (the force control drove it down whenever it lost the surface), it is
        # braked instead of pushed into the next flank. The tangential push that made it slide stops too.
        here = self._foot()
        for _ in range(int(0.05 / self.rig.period)):
            obs = self._obs()
            self._bounded_tick(self.ctl.torques(obs.q, obs.qd, here, force_bound=bound), res, bound)
        start = self._foot()
        off = start + self.p.retract_clearance_m * normal
        self._lift_along([off, np.array([off[0], off[1], max(hover, off[2] + 0.01)])], res, bound)
        q = self._obs().q
        self.rig.drives.set_positions(q, self.rig.kinematics.gravity_torques(q))  # hold there, on the position loops
        for _ in range(int(0.05 / self.rig.period)):
            self._tick()

    def _lift_along(self, waypoints: list[np.ndarray], res: ProbeResult, bound: float) -> None:
        """Move a Cartesian target along the waypoints at the retract speed; the foot follows it with the
        bounded force. Gives up (an abort, drives off) if the foot is not where the target is in time."""
        step = self.p.retract_speed_m_s * self.rig.period
        target = self._foot()
        t, limit = 0.0, self.p.retract_timeout_s
        for waypoint in waypoints:
            while True:
                gap = waypoint - target
                dist = float(np.linalg.norm(gap))
                target = waypoint if dist <= step else target + gap * (step / dist)
                obs = self._obs()
                force = self._bounded_tick(self.ctl.torques(obs.q, obs.qd, target, force_bound=bound), res, bound)
                t += self.rig.period
                # there once the target is: on the path, or off the ground and lagging it a little (the soft
                # position loop sags a few mm under model error; the swing that follows lifts it anyway)
                err = float(np.linalg.norm(self._foot() - waypoint))
                free = force < self.p.contact_threshold_n
                if dist <= step and (err < 0.003 or (free and err < 0.015)):
                    break
                if t > limit:
                    raise ProbeAbort(f"foot stuck: {1e3 * err:.0f} mm from its retract path after {limit:g} s "
                                     f"under the {bound:g} N bound" + ("" if free else ", still in contact"))

    def _bounded_tick(self, torques: np.ndarray, res: ProbeResult, bound: float) -> float:
        """One retract tick under the force bound; returns |F| of the contact force (the latest F/T record)."""
        self.rig.drives.set_torques(torques)
        self._log_force_command(self.ctl.last_force, res)
        obs = self._tick(check=False)
        magnitude = float(np.linalg.norm(self._contact(obs)))
        if obs.wrench:  # the bound is checked on each new record
            if obs.t_ns < self._retract_measured_from:
                res.slip_impact_force_max = max(res.slip_impact_force_max, magnitude)
            else:
                res.retract_force_max = max(res.retract_force_max, magnitude)
                if magnitude > bound:
                    raise ProbeAbort(f"retract force {magnitude:.1f} N over its {bound:g} N bound")
        self._safety(obs, force=False)  # the bound above is tighter than the force limit
        return magnitude

    # -- helpers ------------------------------------------------------------------------------
    def _force_tick(self, force: np.ndarray, res: ProbeResult) -> Observation:
        """Command the foot force `force` (every axis on force, closed on the contact force), then tick."""
        obs = self._obs()
        contact = self._contact(obs)
        kin, drives = self.rig.kinematics, self.rig.drives
        kin.update(obs.q)  # the workspace holds obs's kinematics (sense put them there, unless a move asked others)
        force_command(obs.qd, force, contact, self.ctl.state, self._force_gains, kin.workspace, drives.command,
                      drives.command_words)
        self._log_force_command(force, res)
        return self._tick(check=False)  # the ramps check slip first: a slipping foot spikes the force

    def _log_force_command(self, force: np.ndarray, res: ProbeResult) -> None:
        rec = self.rig.recorder
        if rec is None:
            return
        rows = self._force_rows
        if rec is not self._rows_of or rows is None:  # the topic's rows, once per recorder
            self._rows_of = rec
            rows = self._force_rows = rec.rows("/probe/force_command", ForceCommand, {"frame_id": "world"})
        rows.append(self.rig.clock.now_ns(), force.tolist(), (res.probe_id,))

    def _tick(self, check: bool = True) -> Observation:
        obs = self.rig.tick()
        self.obs = obs
        self._sense(obs)
        if obs.wrench:
            self._last_ft_t = obs.t_ns
        if obs.markers is not None and obs.markers.visible.all():
            self._last_track_t = obs.t_ns
            t = obs.markers.t_ns
            if self._frames.newest() != t:
                self._frames.append(t, marker_centroid(obs.markers.positions, obs.markers.visible)[0])
        if check:
            self._safety(obs)
        return obs

    def _sense(self, obs: Observation) -> None:
        """What every phase asks of a tick, in one compiled call (`rig.update.sense`): the kinematics at its joint
        angles, the contact force (from its latest F/T record, or without one this tick from the latest before:
        it still describes the contact) and the bounds it broke."""
        w: WrenchSample | None = obs.wrench[-1] if obs.wrench else self.rig.ft.latest
        flags = 0 if w is None else READING | READING_NEW if obs.wrench else READING
        kin, bounds = self.rig.kinematics, self._bounds
        contact = np.empty(3)
        self._broken = sense(obs.q, _NO_READING if w is None else w.force, flags, bounds.table, bounds.values,
                             kin.workspace, contact)
        kin.cached(obs.q)
        contact.flags.writeable = False
        self._contact_at = (obs, contact)
        self._sensed = obs

    def _obs(self) -> Observation:
        return self.obs if self.obs is not None else self._tick()

    def _foot(self) -> np.ndarray:
        return self.rig.kinematics.foot_position(self._obs().q)

    def _contact(self, obs: Observation) -> np.ndarray:
        """The contact force at `obs` (read-only: a tick asks for it twice, and gets it once)."""
        if self._contact_at[0] is obs:
            return self._contact_at[1]
        f = self.rig.contact_force(obs)
        if f is None:  # no record this tick: the latest one still describes the contact
            w = self.rig.ft.latest
            f = np.zeros(3) if w is None else self.rig.kinematics.contact_force(obs.q, w.force)
        f.flags.writeable = False
        self._contact_at = (obs, f)
        return f

    def _onset_mu(self, res: ProbeResult, slip_direction: float) -> float:
        return onset_mu(np.asarray(res.mu_trace), np.asarray(res.dir_trace), np.asarray(res.t_trace), slip_direction,
                        self._slip_stamp, self.p.rotation_hz)

    def _peak_mu(self, trace: list[float]) -> float:
        return peak_mu(np.asarray(trace, dtype=float), peak_window(self.rig.period))

    def _tracked(self, noise_since: int | None = None, rested: bool = False) -> None:
        """Start a phase's slip test once the first complete tracker frame stamped at or after now is in: by
        stamp, not by arrival (frames arrive a few ms after their exposure), so the offline labels read the
        same frames. `noise_since`: the settle began then; its frames give the stream's noise, and so the slip
        test's trailing mean (contract.probemaths.smoothing_frames). `rested`: the foot rested under load
        before the phase, whose frames are then its reference (contract.probemaths.slide_reference)."""
        since = self._obs().t_ns
        for _ in range(int(self.p.tracker_timeout_s / self.rig.period) + 1):
            if self._frames.newest() >= since:
                frames = self._frames
                if noise_since is not None:
                    settle = frames.between(noise_since, since, after=True)
                    self._smoothing = (1, 1) if not len(settle[0]) else (
                        smoothing_frames(*settle, self.p), smoothing_frames(*settle, self.p, REST_REFERENCE_NS))
                self._n = self._smoothing[1] if rested else self._smoothing[0]
                self._phase_start, self._reference, self._tested_ns = since, None, since - 1
                rest = np.array(frames.between(since - REST_REFERENCE_NS, since - 1)[1][:, :2]) if rested \
                    else np.zeros((0, 2))
                self._rested = bool(len(rest))
                if len(rest):
                    self._reference = (np.sum(rest, axis=0), len(rest))
                self._slide_frames()  # the phase's first frame: no slide yet
                return
            self._tick()
        raise ProbeAbort("tracker dropout: no foot position")

    def _slipped(self, obs: Observation) -> float | None:
        """Slip direction (rad) if the tracked foot slid (contract.probemaths.find_slip on the phase's newest
        frame, the labeller's rule), else None."""
        if obs.markers is None or not obs.markers.visible.all():
            if obs.t_ns - self._last_track_t > self.p.tracker_timeout_s * 1e9:
                raise ProbeAbort("tracker dropout during the probe")
            return None
        found = self._slide_frames()  # None too on a tick without a new frame
        if found is None:
            return None
        self._slip_stamp = found[1]
        return found[2]

    def _slide_frames(self) -> tuple[int, int, float] | None:
        """The slip test on each of the phase's frames it has not read yet, against the frames before it (the
        latest SLIDE_HISTORY_NS of them and more, as `_tick` keeps them); each frame then joins the reference
        while in its window (contract.probemaths.slide_reference). The first slip found, or None."""
        if self._frames.newest() <= self._tested_ns:
            return None  # no new frame since the last tick (the tracker runs at 200 Hz, the loop at 1 kHz)
        times, points = self._frames.between(self._phase_start, None)
        for k in range(int(np.searchsorted(times, self._tested_ns, side="right")), len(times)):
            t, xy = int(times[k]), points[k]
            self._tested_ns, ref = t, self._reference
            found = find_slip(times[:k + 1], points[:k + 1], xy if ref is None else ref[0] / ref[1],
                              self._n, self.p, last=True)
            if ref is None or (not self._rested and t < self._phase_start + REFERENCE_NS):  # its first frames
                self._reference = (xy[:2].copy(), 1) if ref is None else (ref[0] + xy[:2], ref[1] + 1)
            if found is not None:
                return found
        return None

    def _safety(self, obs: Observation, force: bool = True) -> None:
        """The bounds of every tick: drives' feedback fresh and none faulted, the F/T streaming and not over the
        force limit (with `force`), the joints inside their limits. The sound case is two compiled calls; the
        messages are made where a bound is broken."""
        drives = self.rig.drives
        if not drives.sound(obs.t_ns - self._can_timeout_ns):
            self._drive_fault(obs)
        lost = self.rig.ft.lost - self._ft_lost_at_start
        if obs.t_ns - self._last_ft_t > self.p.ft_timeout_s * 1e9 or lost > self.p.max_ft_lost:
            raise ProbeAbort(f"F/T stream lost ({lost} records missing in this probe)")
        w = obs.latest_wrench if force else None
        if obs is self._sensed:  # the bounds are known
            broken = self._broken & (JOINT_OUTSIDE | FORCE_OVER) if force else self._broken & JOINT_OUTSIDE
        else:
            broken = not _within(obs.q, self._q_low, self._q_high, _NO_FORCE if w is None else w.force,
                                 self._force_limit_sq)
        if broken or (w is not None and w.status & STATUS_SATURATED):
            self._bound_broken(obs, w)

    def _drive_fault(self, obs: Observation) -> None:
        stale = self.rig.drives.stale(obs.t_ns - self._can_timeout_ns)
        if stale:
            ms = self.p.can_timeout_s * 1e3
            raise ProbeAbort(f"CAN feedback lost: no TPDO from {', '.join(stale)} for {ms:.0f} ms")
        faulted = self.rig.drives.faulted()
        if faulted:
            raise ProbeAbort(f"drive fault on node(s) {faulted} (EMCY {self.rig.drives.emcy[-1][1]:#06x})"
                             if self.rig.drives.emcy else f"drive fault on node(s) {faulted}")

    def _bound_broken(self, obs: Observation, w: WrenchSample | None) -> None:
        """The force limit first (with `w`, the reading it checks), then the joints'."""
        if w is not None:
            fx, fy, fz = w.force.tolist()
            if w.saturated or fx * fx + fy * fy + fz * fz > self._force_limit_sq:
                raise ProbeAbort(f"force limit: |F| = {np.linalg.norm(w.force):.1f} N"
                                 + (" (sensor saturated)" if w.saturated else ""))
        self._check_joint_limits(obs.q)

    def _check_joint_limits(self, q: np.ndarray) -> None:
        if not _within(q, self._q_low, self._q_high, _NO_FORCE, 0.0):
            raise ProbeAbort(f"joint limit: q = {np.round(q, 3)}")

    def _ensure_enabled(self) -> None:
        if self.rig.drives.faulted():
            self.rig.drives.fault_reset()
            for _ in range(3):
                self.rig.tick()
        self.rig.enable()

    def _phase(self, phase: ProbePhase, res: ProbeResult) -> None:
        self.current_phase = phase
        self._event(ProbeEvent.PHASE, phase, res)

    def _event(self, kind: ProbeEvent.Kind, phase: ProbePhase, res: ProbeResult) -> None:
        rec = self.rig.recorder
        if rec is None:
            return
        obs = self.obs
        f = self._contact(obs) if obs is not None else np.zeros(3)
        ev = ProbeEvent(kind=kind, probe_id=res.probe_id, foothold_id=res.foothold_id, phase=phase,
                        target_x=float(res.target[0]), target_y=float(res.target[1]),
                        target_z=float(np.nan_to_num(res.target[2])), fx=f[0], fy=f[1], fz=f[2],
                        mu_f=float(np.nan_to_num(res.mu_f)), slip_direction=float(np.nan_to_num(res.slip_direction)),
                        outcome=OUTCOMES[res.outcome] if kind in (ProbeEvent.RESULT, ProbeEvent.ABORT)
                        else ProbeOutcome.OUTCOME_UNSPECIFIED, held=res.held, reason=res.reason)
        if kind == ProbeEvent.RESULT:
            ev.retract_force_max, ev.retract_force_bound = res.retract_force_max, self.p.retract_bound_n
            ev.slip_impact_force_max = res.slip_impact_force_max
        rec.write("/probe/events", ev, self.rig.clock.now_ns())

"""Probes found in the streams, for logs without the prober's events (a lab's bag imported with `footprobe import`).

A probe leaves the same marks in the contact force whoever ran it (paper Fig. 2): the foot lands (F_z crosses the
contact threshold), settles, the normal ramp takes F_z from the threshold to F_zmax at a constant rate, the
tangential ramp starts at the plateau, and the retract lifts the foot off (F_z back to nothing). This finds those
instants and writes them as the events the prober would have written (CONTACT, PHASE NORMAL_RAMP, TANGENTIAL_RAMP,
RETRACT, RESULT), so the labeller labels them as it labels any probe: the slip still comes from the tracked foot,
μ_F from the F/T.

The instants come from fits, not from where the noisy F_z first crosses a level: the normal ramp's from a line
fitted to it, the tangential ramp's start from the phase of the rotating force (find_probes). The slip is measured
against the mean of where the foot rested before the tangential ramp began, and stamped where it crossed the slip
distance between frames (contract.probemaths.find_slip), so a start a few ms off moves few labels.

A log that ends while the foot is still on the ground ends inside a probe: that probe gets no RESULT, and is
labelled `incomplete`, as a probe the prober never finished.
"""

from __future__ import annotations

import numpy as np

from contract.probemaths import ProbeProtocol, sample_period_s
from logformat.messages.probe_pb2 import ProbeEvent, ProbePhase

OFF_FRACTION = 0.5  # F_z below this fraction of the contact threshold is off the ground (hysteresis: it settles at it)
OFF_S = 0.1  # ... for this long (longer than a landing's bounces on an edge, shorter than a swing)
MIN_LOADED_S = 0.02  # a probe's F_z is above the contact threshold this long at least (bouncing off an edge: 50 ms)
SMOOTH_S = 0.005  # F_z's trailing mean before the off threshold (the F/T's noise is ~0.06 N)
RAMP_FIT = (1 / 3, 0.8)  # the normal ramp's line is fitted to F_z between these fractions of F_zmax
RAMP_RATE = (0.5, 2.0)  # ... and is the protocol's ramp if its slope is within these factors of the commanded
PLATEAU_TOLERANCE = 0.1  # ... and its plateau is F_zmax within this fraction
PLATEAU_FRACTION = 0.95  # the ramp has ended once F_z passes this fraction of F_zmax ...
PLATEAU_S = (0.03, 0.13)  # ... and the plateau's level is F_z's median this long after that
AFTER_OFF_S = 0.03  # the slip search runs this far past lift-off: a foot sliding off an edge is seen just after
PHASE_WINDOW_S = (0.03, 0.2)  # the rotating force's phase is read here after the ramp's start (before any slip:
#                               at 0.25/s the ramp asks μ 0.05 by then; the lowest footholds measured slip at 0.09)
MIN_FIT_SAMPLES = 10  # F/T records a ramp's line and its plateau's median are fitted to, at least
MIN_PHASE_SAMPLES = 20  # ... and the rotating force's phase is read from
MIN_PROBES_FOR_LAG = 5  # probes whose phase and ramp end give the force loop's lag
MAX_PHASE_JUMP_S = 0.004  # a probe whose phase start is further than this from the log's lag keeps its ramp end
LANDING_S = 0.02  # the foot's velocity before it touched is read over this long ...
LANDING_TOLERANCE = 0.25  # ... and is the approach's within this fraction of its speed, on each axis

Events = list[tuple[int, ProbeEvent]]


def contact_spans(t_ns: np.ndarray, fz: np.ndarray, p: ProbeProtocol,
                  foot_xyz: np.ndarray | None = None) -> list[tuple[int, int, bool]]:
    """(first, last, ended) sample indices of each stretch on the ground long enough to be a probe: on at the first
    record above the contact threshold (as the prober decides it), off once the smoothed F_z has stayed below half
    of it for OFF_S; `ended` False for the stretch the log ends in (the foot never came off). Not a probe: a
    stretch loaded for less than MIN_LOADED_S (a foot dragged in a swing), or one that begins beyond the force
    limit (a leg that starts its session on the ground: 272 N as the simulation settles); unless, with the foot's
    positions at the same times (`foot_xyz`, from the joints), it is a landing (`is_landing`) that bore nothing:
    the foot met an edge and slid off it before any load (the prober's `slipped_normal`). Such a span lasts until
    the foot rose above where it landed (`landing_end`)."""
    if len(t_ns) < 2:
        return []
    period = sample_period_s(t_ns)
    win, run = max(1, round(SMOOTH_S / period)), max(1, round(OFF_S / period))
    smooth = np.convolve(fz, np.ones(win) / win, mode="full")[: len(fz)]  # trailing: a sample sees only the past
    low = (smooth < OFF_FRACTION * p.contact_threshold_n).astype(np.int32)
    off = np.flatnonzero(np.convolve(low, np.ones(run, dtype=np.int32), mode="valid") == run)  # a run starts here
    on = np.flatnonzero(fz > p.contact_threshold_n)
    spans: list[tuple[int, int, bool]] = []
    i = 0
    while True:
        k = int(np.searchsorted(on, i))
        if k >= len(on):
            return spans
        a = int(on[k])
        j = int(np.searchsorted(off, a))
        b = int(off[j]) if j < len(off) else len(fz) - 1
        loaded = np.count_nonzero(fz[a:b + 1] > p.contact_threshold_n) * period  # a drag in a swing: a few ms
        landing = fz[a:a + max(1, round(p.settle_s / period))]  # a probe lands at the approach's speed
        if ((t_ns[b] - t_ns[a]) * 1e-9 >= p.settle_s or j >= len(off)) and loaded >= MIN_LOADED_S \
                and landing.max() <= p.force_limit_n:
            spans.append((a, b, j < len(off)))
        elif foot_xyz is not None and is_landing(t_ns, foot_xyz, a, p):
            b = landing_end(t_ns, foot_xyz, a, p)
            spans.append((a, b, b < len(fz) - 1))
        i = b + 1


def is_landing(t_ns: np.ndarray, foot_xyz: np.ndarray, a: int, p: ProbeProtocol) -> bool:
    """The foot reached sample `a` as the prober's approach brings it down: straight down at the approach speed
    over the LANDING_S before it (within LANDING_TOLERANCE of that speed, on each axis). A drag in a swing moves
    sideways or up at tens of cm/s, and a foot sliding off an edge falls faster."""
    k = int(np.searchsorted(t_ns, int(t_ns[a]) - int(LANDING_S * 1e9)))
    dt = (int(t_ns[a]) - int(t_ns[k])) * 1e-9
    if dt < 0.5 * LANDING_S:
        return False
    v = (foot_xyz[a] - foot_xyz[k]) / dt
    slack = LANDING_TOLERANCE * p.approach_speed_m_s
    return bool(np.hypot(v[0], v[1]) <= slack and abs(v[2] + p.approach_speed_m_s) <= slack)


def landing_end(t_ns: np.ndarray, foot_xyz: np.ndarray, a: int, p: ProbeProtocol) -> int:
    """The sample at which a foot that landed at `a` and bore nothing was lifted: first back above where it landed
    by the retract's clearance (the prober lifts it off along the contact normal by that much, then up), at most
    one phase timeout after the settle; the log's last sample if neither comes."""
    last = int(np.searchsorted(t_ns, int(t_ns[a]) + int((p.settle_s + p.phase_timeout_s) * 1e9)))
    above = np.flatnonzero(foot_xyz[a:last, 2] >= foot_xyz[a, 2] + p.retract_clearance_m)
    return a + int(above[0]) if len(above) else min(last, len(t_ns) - 1)


def normal_ramp(t_ns: np.ndarray, fz: np.ndarray, a: int, b: int, p: ProbeProtocol) -> tuple[int, int] | None:
    """(start, end) times of the normal ramp in the contact span a..b: where the line fitted to it meets the contact
    threshold (where the prober starts it) and the plateau after it. None without a ramp to F_zmax. The landing's
    impact, in the settle, can spike past F_zmax: the ramp is looked for after it."""
    a = int(np.searchsorted(t_ns, t_ns[a] + int(p.settle_s * 1e9)))
    top = _ramp_top(t_ns, fz, a, b, p)
    if top is None:
        return None
    lo, hi = (f * p.fz_max_n for f in RAMP_FIT)
    below = np.flatnonzero(fz[a:top] <= lo)  # the ramp's own crossing: not a landing's spike before it
    first = a + int(below[-1]) + 1 if len(below) else a
    above = np.flatnonzero(fz[first:top] >= hi)
    ramp = np.arange(first, first + int(above[0]) if len(above) else top)
    t_top = int(t_ns[top])
    after = _plateau(t_ns, fz, top)
    if len(ramp) < MIN_FIT_SAMPLES or len(after) < MIN_FIT_SAMPLES:
        return None
    x = (t_ns[ramp] - t_top) * 1e-9
    slope, offset = np.polyfit(x, fz[ramp], 1)
    plateau = float(np.median(after))
    if not RAMP_RATE[0] < slope / p.normal_ramp_n_per_s < RAMP_RATE[1] or \
            abs(plateau - p.fz_max_n) > PLATEAU_TOLERANCE * p.fz_max_n:
        return None  # not the protocol's ramp to F_zmax: the foot gave way in it, or a landing's spike
    start = t_top + int((p.contact_threshold_n - offset) / slope * 1e9)
    end = t_top + int((plateau - offset) / slope * 1e9)
    return start, end


def _plateau(t_ns: np.ndarray, fz: np.ndarray, top: int) -> np.ndarray:
    """F_z over PLATEAU_S after the sample `top`."""
    first, last = (int(np.searchsorted(t_ns, int(t_ns[top]) + int(s * 1e9))) for s in PLATEAU_S)
    return fz[first:last]


def _ramp_top(t_ns: np.ndarray, fz: np.ndarray, a: int, b: int, p: ProbeProtocol) -> int | None:
    """The first sample in a..b where F_z reaches PLATEAU_FRACTION of F_zmax and holds F_zmax after it: a foot
    bouncing on an edge as it lands spikes there too (28 N within a 0-12 N settle, on blocks)."""
    reached = np.flatnonzero(fz[a:b] >= PLATEAU_FRACTION * p.fz_max_n)
    starts = reached[np.r_[True, np.diff(reached) > 1]] if len(reached) else reached
    for k in starts:
        after = _plateau(t_ns, fz, a + int(k))
        level = float(np.median(after)) if len(after) >= MIN_FIT_SAMPLES else np.nan
        if abs(level - p.fz_max_n) <= PLATEAU_TOLERANCE * p.fz_max_n:
            return a + int(k)
    return a + int(starts[0]) if len(starts) else None


def _event(kind: int, pid: int, phase: int, target: np.ndarray,
           **fields: float | str) -> ProbeEvent:
    x, y, z = (float(v) for v in target)
    ev = ProbeEvent(probe_id=pid, foothold_id=f"found{pid:03d}", target_x=x, target_y=y, target_z=z,
                    **fields)  # type: ignore[arg-type]  # the stub types each keyword; these are the event's
    ev.kind, ev.phase = kind, phase  # type: ignore[assignment]  # the enums' numbers, as the callers pass them
    return ev


def rotation_start(t_ns: np.ndarray, force: np.ndarray, near: int, p: ProbeProtocol) -> float | None:
    """When the measured tangential force's rotation began, s relative to `near` (a time within half a turn of it):
    the protocol turns F_T at `rotation_hz` from `start_direction_rad`, so the phase of the ground's reaction over
    PHASE_WINDOW_S after `near`, less ω t, dates the start to a fraction of a ms. It lags the command by what the
    force loop lags at that frequency; find_probes takes that lag out. None without a rotation to read."""
    if p.rotation_hz <= 0:
        return None
    lo, hi = (int(np.searchsorted(t_ns, near + int(x * 1e9))) for x in PHASE_WINDOW_S)
    if hi - lo < MIN_PHASE_SAMPLES:
        return None
    t = (t_ns[lo:hi] - near) * 1e-9
    z = -(force[lo:hi, 0] + 1j * force[lo:hi, 1])  # the foot's push: the reaction's opposite
    w = 2 * np.pi * p.rotation_hz
    c = np.sum(np.abs(z) * np.exp(1j * (np.angle(z) - w * t)))
    if abs(c) < 1e-12:
        return None
    turn = 1.0 / p.rotation_hz
    return float(((p.start_direction_rad - np.angle(c)) / w + turn / 2) % turn - turn / 2)


def find_probes(t_ns: np.ndarray, force: np.ndarray, foot_xyz: np.ndarray, p: ProbeProtocol,
                control_period_ns: int = 0) -> dict[int, Events]:
    """Probes from the world contact force (N, 3) at F/T times `t_ns`, as {probe id: [(time, event)]}; a probe's
    target is where the foot was at contact (`foot_xyz` (N, 3) at the same times). A probe the log ends in
    has no RETRACT and no RESULT.

    The tangential ramp starts on the control tick after the normal ramp reached F_zmax (the prober's loop): the
    fitted ramp's end plus one control period (`control_period_ns`, the log's: a Net F/T streams up to 7 kHz,
    whatever the prober's tick). That end is good to a ms or two; the rotating force's phase
    (`rotation_start`) is good to a fraction of one, but lags by the force loop's delay at `rotation_hz`. With
    MIN_PROBES_FOR_LAG probes or more, that delay is the log's median of (phase start - ramp end), and each probe's
    start is its phase start less it."""
    fz = force[:, 2]
    spans = contact_spans(t_ns, fz, p, foot_xyz)
    ramps = [normal_ramp(t_ns, fz, a, b, p) for a, b, _ in spans]
    starts = {k: r[1] + control_period_ns for k, r in enumerate(ramps) if r and r[1] < t_ns[spans[k][1]]}
    phases = {k: rotation_start(t_ns, force, t, p) for k, t in starts.items()}
    lags = [ph * 1e9 for ph in phases.values() if ph is not None]
    if len(lags) >= MIN_PROBES_FOR_LAG:
        lag = float(np.median(lags))
        for k, ph in phases.items():
            if ph is not None and abs(ph * 1e9 - lag) < MAX_PHASE_JUMP_S * 1e9:
                starts[k] += int(round(ph * 1e9 - lag))
    out: dict[int, Events] = {}
    for k, (a, b, ended) in enumerate(spans):
        pid, target, t_contact, ramp = len(out) + 1, foot_xyz[a], int(t_ns[a]), ramps[k]
        t_off = int(t_ns[b]) + int(AFTER_OFF_S * 1e9)
        # no ramp to the plateau: the foot gave way in it (or the probe stopped); the ramp began after the settle
        t_normal = max(ramp[0], t_contact) if ramp else t_contact + int(p.settle_s * 1e9)
        evs: Events = [(t_contact, _event(ProbeEvent.PROBE_START, pid, ProbePhase.APPROACH, target)),
                       (t_contact, _event(ProbeEvent.CONTACT, pid, ProbePhase.APPROACH, target, fz=float(fz[a]))),
                       (t_normal, _event(ProbeEvent.PHASE, pid, ProbePhase.NORMAL_RAMP, target))]
        if k in starts:
            evs.append((starts[k], _event(ProbeEvent.PHASE, pid, ProbePhase.TANGENTIAL_RAMP, target)))
        if ended:  # a probe the log ends in never retracted: no RESULT, so it is labelled incomplete
            evs.append((t_off, _event(ProbeEvent.PHASE, pid, ProbePhase.RETRACT, target)))
            evs.append((t_off, _event(ProbeEvent.RESULT, pid, ProbePhase.DONE, target, reason="found in the streams")))
        out[pid] = evs
    return out

"""Offline μ_F labels: every probe re-measured from the raw streams of its log.

Nothing the rig concluded online is used: the events only say *when* each phase began (and which
foothold was meant), and the label comes from the logged F/T records (turned into the world contact
force with the logged joint angles and the leg model), the tracked markers (slip) and the protocol's
thresholds. The definition of μ_F at slip onset is the one the probe uses (:func:`contract.probemaths.onset_mu`).
The online values are kept beside the offline ones, and every disagreement is reported.

Outcomes: slipped, held, slipped_normal, aborted (the rig aborted the probe before it measured), and
incomplete (the log lacks what a label needs: no result event, or no F/T or marker data in the ramp).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from analysis.detect import OFF_FRACTION, PLATEAU_FRACTION, PLATEAU_TOLERANCE, SMOOTH_S, find_probes
from contract.errors import LogError
from contract.leg import JOINTS, MASS_BELOW_SENSOR, contact_force, foot_position, marker_centroid
from contract.probemaths import (
    CONTROL_PERIOD_S,
    LABELLED,
    REFERENCE_NS,
    REST_REFERENCE_NS,
    SPEED_SPAN_NS,
    ProbeProtocol,
    find_slip,
    force_ratio,
    onset_mu,
    peak_mu,
    peak_window,
    push_direction,
    sample_period_s,
    slide_reference,
    smoothing_frames,
)
from logformat.messages.probe_pb2 import ProbeEvent, ProbeOutcome, ProbePhase
from logformat.reader import Log, cached_per_file
from logformat.topics import OUTCOME_NAMES


@dataclass
class ProbeLabel:
    probe_id: int
    foothold_id: str
    target_x: float
    target_y: float
    target_z: float
    mu_f: float
    outcome: str
    slip_direction: float
    t_start_ns: int
    t_tangential_ns: int
    t_slip_ns: int
    t_end_ns: int
    online_mu_f: float
    online_outcome: str
    agrees: bool
    note: str = ""


@dataclass
class _Streams:
    ft_t: np.ndarray
    force: np.ndarray  # (N, 3) contact force, world
    mk_t: np.ndarray
    centroid: np.ndarray  # (M, 3), frames with every marker visible
    foot: np.ndarray  # (N, 3) the foot centre at each F/T record, from the joints (a found probe's target)
    tracked: bool = True  # False: nothing tracked the foot, the slip comes from the forces
    control_period_ns: int = 0  # the prober's tick (control_period_ns)


def label_log(path: str | Path, mu_tolerance: float = 0.03) -> tuple[list[ProbeLabel], dict]:
    """Labels of every probe in the log and a summary with the disagreements."""
    return _label_log(path, mu_tolerance)


@cached_per_file(maxsize=4)
def _label_log(path: str, mu_tolerance: float) -> tuple[list[ProbeLabel], dict]:
    with Log.open(path) as log:
        protocol = log_protocol(log)
        probes = probe_events(log)
        streams = _streams(log) if probes or _has_streams(log) else None
    found = find_probes(streams.ft_t, streams.force, streams.foot, protocol, streams.control_period_ns) \
        if streams is not None else {}
    source = "events" if probes else "streams"
    labels = [_label(pid, evs, streams, protocol, mu_tolerance, found=not probes)
              for pid, evs in sorted((probes or found).items())]
    disagreements = [{"probe_id": lb.probe_id, "foothold_id": lb.foothold_id, "offline": [lb.outcome, lb.mu_f],
                      "online": [lb.online_outcome, lb.online_mu_f], "note": lb.note}
                     for lb in labels if not lb.agrees]
    counts = {k: sum(lb.outcome == k for lb in labels) for k in (*LABELLED, "aborted", "incomplete")}
    summary = {"probes": len(labels), "outcomes": counts, "agree": len(labels) - len(disagreements),
               "mu_tolerance": mu_tolerance, "disagreements": disagreements, "log": str(path), "source": source}
    if probes and streams is not None:
        found_labels = [_label(pid, evs, streams, protocol, mu_tolerance, found=True) for pid, evs in found.items()]
        summary["streams_check"] = compare_found(labels, found_labels)
    return labels, summary


def compare_found(labels: list[ProbeLabel], found: list[ProbeLabel], within: float = 0.01) -> dict:
    """How the probes found in the streams match the event-labelled ones: each event probe is matched by the found
    probe whose contact falls inside it; `within` counts labelled matches whose μ_F differs by at most `within`."""
    starts = np.array([f.t_start_ns for f in found], dtype=np.int64)
    matched, close, diffs, same_outcome = 0, 0, [], 0
    for lb in labels:
        if lb.outcome in ("aborted", "incomplete"):
            continue
        i = np.flatnonzero((starts >= lb.t_start_ns) & (starts <= lb.t_end_ns))
        if not len(i):
            continue
        matched += 1
        f = found[int(i[0])]
        same_outcome += f.outcome == lb.outcome
        if lb.outcome in LABELLED and f.outcome in LABELLED:
            diffs.append(abs(f.mu_f - lb.mu_f))
            close += bool(diffs[-1] <= within)
    measured = sum(lb.outcome not in ("aborted", "incomplete") for lb in labels)
    return {"event_probes": measured, "found": matched, "extra": max(0, len(found) - matched),
            "same_outcome": same_outcome, "labelled_pairs": len(diffs), "within": within, "within_count": close,
            "max_abs_diff": float(max(diffs)) if diffs else float("nan")}


def write_labels(labels: list[ProbeLabel], path: str | Path, inputs: Sequence[str | Path] = (),
                 force: bool = False) -> Path:
    """The labels as parquet, written whole or not at all (pyarrow deletes a path whose write failed)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from contract.output import atomic_output

    rows = [asdict(lb) for lb in labels]
    fields = list(ProbeLabel.__dataclass_fields__)
    table = pa.table({f: [r[f] for r in rows] for f in fields}) if rows else \
        pa.table({f: pa.array([], type=pa.string()) for f in fields})
    with atomic_output(path, inputs, force) as tmp:
        pq.write_table(table, tmp)
    return Path(path)


def read_labels(path: str | Path) -> list[ProbeLabel]:
    import pyarrow.parquet as pq

    table = pq.read_table(path).to_pylist()
    return [ProbeLabel(**row) for row in table]


# -- reading the log --------------------------------------------------------------------------------
def log_protocol(log: Log) -> ProbeProtocol:
    """The protocol the log's probes ran with (the defaults for a log that does not say)."""
    meta = log.metadata().get("footprobe.protocol")
    return ProbeProtocol.model_validate_json(meta["json"]) if meta and "json" in meta else ProbeProtocol()


def probe_events(log: Log) -> dict[int, list[tuple[int, ProbeEvent]]]:
    out: dict[int, list[tuple[int, ProbeEvent]]] = {}
    if "/probe/events" not in log.topics:
        return out
    for _, t, ev in log.messages("/probe/events"):
        out.setdefault(ev.probe_id, []).append((t, ev))
    return out


def _has_streams(log: Log) -> bool:
    return {"/ft/wrench", "/drives/state"} <= set(log.topics)


def log_leg_mass(log: Log) -> float:
    """What the log's F/T sensor carries (an imported lab rig says so in `footprobe.leg`; else footprobe's leg)."""
    meta = log.metadata().get("footprobe.leg") or {}
    return float(meta.get("mass_below_sensor_kg", MASS_BELOW_SENSOR))


def _streams(log: Log) -> _Streams:
    """Every F/T record as the world contact force, the tracked foot point, and where the foot was at each record.
    The slip signal is the markers' centroid, or the tracked foot pose in a log without markers (a rigid body's
    origin, which motion capture puts at its markers' centroid unless told otherwise), or the forces in a log with
    neither."""
    tracked = next((t for t in ("/tracker/markers", "/foot/pose") if t in log.topics), None)
    log._require_topics(["/ft/wrench", "/drives/state"])
    ft = log.series("/ft/wrench", ("fx", "fy", "fz"))
    ft_t = ft["t_ns"]
    drives = log.series("/drives/state", ("joint", "position", "torque"))
    q = joint_angles(drives, ft_t, log.path)
    sensor = np.stack([ft["fx"], ft["fy"], ft["fz"]], axis=-1)
    force = contact_force(q, sensor, log_leg_mass(log)).reshape(-1, 3)  # the closed-form leg: no MuJoCo offline
    if tracked is None:  # the joints are the only foot there is: their backlash taken out (what the found probes'
        # targets read too); a tracked log's foot is the tracker's, and its found targets stay the encoders'
        signs = np.sign(joint_torques(drives, ft_t))
        q = q - 0.5 * encoder_backlash(q, signs, force[:, 2], log_protocol(log)) * signs
    if tracked == "/tracker/markers":
        mk_t, centroid = marker_centroids(log.series("/tracker/markers", MARKER_COLUMNS))
    elif tracked == "/foot/pose":
        pose = log.series("/foot/pose", tuple(f"pose.{k}.{a}" for k, axes in (("position", "xyz"),
                                                                              ("orientation", "xyzw")) for a in axes))
        mk_t, centroid = pose["t_ns"], np.stack([pose[f"pose.position.{a}"] for a in "xyz"], axis=-1)
        quat = np.stack([pose[f"pose.orientation.{a}"] for a in "xyzw"], axis=-1)
        loaded = interp_ns(mk_t, ft_t, force[:, 2]) > log_protocol(log).contact_threshold_n if len(ft_t) \
            else np.zeros(len(mk_t), dtype=bool)
        centroid = steadiest_point(centroid, quat, loaded)
    else:
        mk_t, centroid = np.empty(0, dtype=np.int64), np.empty((0, 3))
    foot = foot_position(q)  # the foothold a found probe is at: the tracked point may sit anywhere on the foot
    return _Streams(ft_t, force, mk_t, centroid, foot, tracked is not None, control_period_ns(log))


BACKLASH_MIN_FLIPS = 20  # a joint's torque changes sign on the plateau this often, or its backlash is not fitted
BACKLASH_MAX_RAD = 0.02  # ... and a fit beyond this (1.1 deg: no gear of a probing leg) is no backlash


def joint_torques(st: Mapping[str, np.ndarray], t: np.ndarray) -> np.ndarray:
    """Each joint's latest torque feedback at times t (N, 3), held, not interpolated: its sign flips where the
    feedback's did. Zero where the log carries none (a bag's joint states without efforts)."""
    joints = st["joint"].astype(str)
    out = np.zeros((len(t), len(JOINTS)))
    for k, name in enumerate(JOINTS):
        m = joints == name
        if m.any():
            tp, fp = st["t_ns"][m], np.nan_to_num(st["torque"][m])
            out[:, k] = fp[np.clip(np.searchsorted(tp, t, side="right") - 1, 0, len(tp) - 1)]
    return out


def encoder_backlash(q: np.ndarray, signs: np.ndarray, fz: np.ndarray, p: ProbeProtocol) -> np.ndarray:
    """Each joint's gear backlash (rad) as its encoder shows it, fitted to the log itself: the encoders sit on the
    motors, so a joint's reading moves by its backlash where its torque changes sign (q_encoder = q + b/2 sign τ),
    while a foot on the F_zmax plateau is held by the ground. The encoders' foot's steps between the F/T records
    on the plateau where a torque changed sign are fitted by the Jacobian times those sign changes (least
    squares, residuals beyond 5 MADs out dropped twice: a slip's few records). 0 for a joint that flips fewer
    than BACKLASH_MIN_FLIPS times there, or whose fit is negative or beyond BACKLASH_MAX_RAD.

    Why: without tracking the slip's stamp and direction come from the joints' foot (`_joint_slip`); on `natural`
    and on flat ground at μ 1 the rotating load flips the hip's torque through the ramp, and its backlash jumped
    the foot by ~1 mm, aiming the slip 0.3-3 rad off the tracker's."""
    plateau = np.abs(fz - p.fz_max_n) <= PLATEAU_TOLERANCE * p.fz_max_n
    flips = np.diff(signs, axis=0) / 2.0  # +-1 where a joint's torque changed sign, else 0
    pair = plateau[1:] & plateau[:-1] & np.any(flips != 0, axis=1)  # the pairs that say something of b
    flips = flips[pair]
    counted = np.count_nonzero(flips, axis=0) >= BACKLASH_MIN_FLIPS
    b = np.zeros(len(JOINTS))
    if not counted.any():
        return b
    foot = foot_position(q)
    h = 1e-6  # the Jacobian by differences of the closed-form leg
    J = np.stack([(foot_position(q[1:][pair] + h * np.eye(3)[j]) - foot[1:][pair]) / h for j in range(3)], axis=-1)
    A = (J[:, :, counted] * flips[:, None, counted]).reshape(-1, int(counted.sum()))
    y = np.diff(foot, axis=0)[pair].reshape(-1)
    keep = np.ones(len(y), dtype=bool)
    for _ in range(3):
        fit = np.linalg.lstsq(A[keep], y[keep], rcond=None)[0]
        r = np.abs(y - A @ fit)
        keep = r <= np.median(r) + 5 * 1.4826 * np.median(np.abs(r - np.median(r)))
    b[counted] = np.where((fit > 0) & (fit <= BACKLASH_MAX_RAD), fit, 0.0)
    return b


STEADY_GAIN = 0.8  # the steadiest point is tracked if its frame-to-frame noise is below 0.8 of the origin's


def steadiest_point(position: np.ndarray, quat: np.ndarray, still: np.ndarray) -> np.ndarray:
    """A rigid body's track (positions (n, 3), orientations (n, 4) as x, y, z, w) moved to the point of the body
    that moves least from frame to frame while the foot is at rest (`still`: loaded on a foothold), if that is
    clearly steadier than the body's origin: otherwise the origin's track.

    Why: a rigid body's origin set at the ball (as the README's map does) carries the fit's tilt noise times the
    lever arm from its markers, 0.35-0.65 mm where their centroid has 0.1 mm. Between two frames of a foot at
    rest the point o of the body (body frame) moves by dp + dR o, so o is a least-squares fit over those frame
    pairs (pairs beyond 5 MADs out: a slip's few frames), and it lands at the markers' centroid, the point the
    fit's rotation turns about. A body that does not rotate leaves o undetermined and the origin is kept."""
    from scipy.spatial.transform import Rotation

    still = np.asarray(still, dtype=bool)
    pair = still[1:] & still[:-1]
    if pair.sum() < 20 or not np.isfinite(quat).all() or np.any(np.linalg.norm(quat, axis=-1) == 0):
        return position
    R = Rotation.from_quat(quat).as_matrix()
    dp, dR = np.diff(position, axis=0)[pair], np.diff(R, axis=0)[pair]
    keep = np.ones(len(dp), dtype=bool)
    for _ in range(2):
        o = np.linalg.lstsq(dR[keep].reshape(-1, 3), -dp[keep].reshape(-1), rcond=None)[0]
        r = np.linalg.norm(dp + dR @ o, axis=-1)
        keep = r <= np.median(r) + 5 * 1.4826 * np.median(np.abs(r - np.median(r)))
    moved = position + R @ o
    noise = [np.sqrt(np.mean(np.sum(np.diff(x, axis=0)[pair][keep] ** 2, axis=-1))) for x in (moved, position)]
    return moved if noise[0] < STEADY_GAIN * noise[1] else position


def log_control_period_s(log: Log) -> float:
    """The prober's control period: its rig's configured tick (`drives.sync_period_s`) if the log carries the rig's
    config, else the drives' stream's tick (`control_period_ns`, an imported bag), else CONTROL_PERIOD_S."""
    drives = (log.config() or {}).get("drives") or {}
    if isinstance(drives.get("sync_period_s"), (int, float)) and drives["sync_period_s"] > 0:
        return float(drives["sync_period_s"])
    tick = control_period_ns(log)
    return tick * 1e-9 if tick > 0 else CONTROL_PERIOD_S


def control_period_ns(log: Log) -> int:
    """The prober's control tick in the log: the period of `/drives/command` (one message a tick), else of the
    drives' feedback; 0 if neither streams (never the F/T's rate: a Net F/T streams up to 7 kHz)."""
    for topic in ("/drives/command", "/drives/state"):
        info = log.topics.get(topic)
        if info is not None and info.count > 1 and info.end_ns > info.start_ns:
            return int((info.end_ns - info.start_ns) / (info.count - 1))
    return 0


def joint_angles(st: Mapping[str, np.ndarray], t: np.ndarray, source: object) -> np.ndarray:
    """Joint angles at times t (per joint, linear between the drives' feedback), from a `/drives/state` series
    with `joint` and `position` (of the log `source`, named in the error)."""
    joints = st["joint"].astype(str)
    out = np.empty((len(t), len(JOINTS)))
    for k, name in enumerate(JOINTS):
        m = joints == name
        if not m.any():
            raise LogError(f"{source}: no /drives/state feedback from joint {name!r}")
        out[:, k] = interp_ns(t, st["t_ns"][m], st["position"][m])
    return out


def interp_ns(t: np.ndarray, tp: np.ndarray, fp: np.ndarray) -> np.ndarray:
    """np.interp at ns stamps `t` of the samples `fp` at ns stamps `tp` (not empty), counted from tp's first: ns
    since then are exact as floats, where ns since 1970 step by 256 ns."""
    origin = tp[0]
    return np.interp(np.asarray(t) - origin, np.asarray(tp) - origin, fp)


MARKER_COLUMNS = ("marker_id", "x", "y", "z", "visible")


def marker_centroids(mk: Mapping[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Marker centroid per tracker frame in which every marker is visible (the probe's slip signal), from a
    `/tracker/markers` series with MARKER_COLUMNS."""
    n = int(mk["marker_id"].max()) + 1 if len(mk["t_ns"]) else 0
    frames, inverse = np.unique(mk["t_ns"], return_inverse=True)
    ids = mk["marker_id"].astype(np.intp)
    pos = np.zeros((len(frames), n, 3))
    pos[inverse, ids] = np.stack([mk[c] for c in "xyz"], axis=-1)
    visible = np.zeros((len(frames), n), dtype=bool)
    visible[inverse, ids] = mk["visible"].astype(bool)
    centroid, full = marker_centroid(pos, visible)
    return frames[full], centroid[full]


# -- one probe ----------------------------------------------------------------------------------------
def _label(pid: int, evs: list[tuple[int, ProbeEvent]], s: _Streams | None, p: ProbeProtocol,
           tol: float, found: bool = False) -> ProbeLabel:
    """One probe's label; `found`: its events were found in the streams (analysis.detect), so nothing online
    exists to compare with."""
    first = evs[0][1]
    phases = {ev.phase: t for t, ev in evs if ev.kind == ProbeEvent.PHASE}
    result = next((ev for _, ev in evs if ev.kind == ProbeEvent.RESULT), None)
    target = next((ev for _, ev in reversed(evs) if ev.kind in (ProbeEvent.RESULT, ProbeEvent.CONTACT)), first)
    lb = ProbeLabel(pid, first.foothold_id, first.target_x, first.target_y, target.target_z, float("nan"),
                    "incomplete", float("nan"), evs[0][0], phases.get(ProbePhase.TANGENTIAL_RAMP, 0), 0, evs[-1][0],
                    float(result.mu_f) if result and result.outcome in (ProbeOutcome.SLIPPED, ProbeOutcome.HELD,
                                                                         ProbeOutcome.SLIPPED_NORMAL) else float("nan"),
                    OUTCOME_NAMES[result.outcome] if result else "incomplete", False)
    abort = next(((t, ev) for t, ev in evs if ev.kind == ProbeEvent.ABORT), None)
    measured_until = min(abort[0] if abort else lb.t_end_ns, phases.get(ProbePhase.RETRACT, lb.t_end_ns))
    if result is None:
        lb.note = "no RESULT event: the log ends inside this probe"
    elif s is None:
        lb.note = "no streams"
    else:
        t_contact = next((t for t, ev in evs if ev.kind == ProbeEvent.CONTACT), evs[0][0])
        _measure(lb, phases, measured_until, s, p, t_contact)
        if abort and not (phases.get(ProbePhase.RETRACT, np.inf) <= abort[0] and lb.outcome != "incomplete"):
            lb.outcome, lb.mu_f, lb.note = "aborted", float("nan"), f"aborted: {abort[1].reason}"
        elif abort:
            lb.note = f"aborted after the measurement: {abort[1].reason}"
    if found:
        lb.online_mu_f, lb.online_outcome, lb.agrees = float("nan"), "none", True
        lb.note = lb.note or "found in the streams (no probe events)"
    else:
        lb.agrees = _agree(lb, tol)
    return lb


def _measure(lb: ProbeLabel, phases: Mapping[ProbePhase, int], until: int, s: _Streams, p: ProbeProtocol,
             t_contact: int) -> None:
    normal, tangential = phases.get(ProbePhase.NORMAL_RAMP), phases.get(ProbePhase.TANGENTIAL_RAMP)
    if normal is None:
        lb.note = "the probe never reached the normal ramp"
        return
    n_normal, n_rested = _smoothing(s, t_contact, normal, p)
    slip = _slip(s, normal, tangential if tangential is not None else until, p, n_normal, tangential=False,
                 last=tangential is None)
    if slip is not None:  # gave way under the normal load alone: μ_F = 0, as the probe defines it
        lb.outcome, lb.mu_f, lb.t_slip_ns, lb.slip_direction = "slipped_normal", 0.0, *slip
        return
    if tangential is None:
        lb.note = "no tangential ramp and no slip in the normal ramp"
        return
    slip = _slip(s, tangential, until, p, n_rested, last=True)
    end = slip[0] + 10_000_000 if slip else until  # the onset window ends before the slip frame anyway
    f, t, period = _forces(s, tangential, end)
    if len(f) < 10:
        lb.note = f"only {len(f)} F/T records in the tangential ramp"
        return
    mu = force_ratio(f, p.loaded_n)
    if slip is None:
        lb.outcome, lb.mu_f = "held", peak_mu(mu, peak_window(period))
        return
    direction = push_direction(f)
    lb.outcome, lb.t_slip_ns, lb.slip_direction = "slipped", slip[0], slip[1]
    lb.mu_f = onset_mu(mu, direction, t, slip[1], slip[0], p.rotation_hz)


def _smoothing(s: _Streams, t_contact: int, t_normal: int, p: ProbeProtocol) -> tuple[int, int]:
    """The slip test's trailing means for this probe's tracking stream, in the normal ramp and in the tangential
    ramp (against their references' spans): its noise in the settle, the foot at rest under the contact load
    (contract.probemaths.smoothing_frames), as the prober measures it."""
    if not s.tracked or len(s.mk_t) < 2:
        return 1, 1
    a, b = np.searchsorted(s.mk_t, t_contact, side="right"), np.searchsorted(s.mk_t, t_normal, side="right")
    t, xy = s.mk_t[a:b], s.centroid[a:b]
    return smoothing_frames(t, xy, p), smoothing_frames(t, xy, p, REST_REFERENCE_NS)


def _slip(s: _Streams, start: int, end: int, p: ProbeProtocol, n: int = 1, tangential: bool = True,
          last: bool = False) -> tuple[int, float] | None:
    """The slip between `start` and `end` and its direction: from the tracked foot (_tracked_slip), or from the
    forces in a log where nothing tracked the foot (_force_slip). `last`: the probe's last measured phase, which
    the retract or an abort ended."""
    if s.tracked:
        return _tracked_slip(s, start, end, p, n, last, rested=tangential)
    return _force_slip(s, start, end, p, tangential)


FORCE_SLIP_N = 0.3  # without tracking: F_z leaving F_zmax by this fraction of it, or ...
FORCE_SLIP_MU = 0.1  # ... |F_T|/F_z this far below what the ramp asks, is the foot giving way
JOINT_SLIDE_M = 0.0003  # ... and its direction the joints' foot's slide over 20 ms, once that is this long
FORCE_SLIP_S = 0.01  # for this long (a transient as the ball rolls onto an edge lasts a few ms)
# ... unless the forces then follow the ramp again for a quarter turn before it ends: on natural a foot that hopped
# 1 mm (F_z 36 N, then 3 N) bore the next turn, and slipped only one turn later, where the tracker saw it
FORCE_RECOVER_TURNS = 0.25


def _force_slip(s: _Streams, start: int, end: int, p: ProbeProtocol, tangential: bool) -> tuple[int, float] | None:
    """The slip from the forces alone: the ground stops bearing what the probe asks. In the tangential ramp F_z
    leaves its plateau (a foot that gives way falls or lands: on the virtual rig's blocks F_z went to 0 or to 40-50 N
    within 10 ms) or |F_T|/F_z falls behind the ramp (a foot that slides on a flat face bears no more); in the normal
    ramp F_z falls below what the ramp asks. The direction is the push's at that moment (a foot slides the way it
    is pushed, within the 10-30° the slide lags the turning force)."""
    if tangential:  # a probe that holds unloads after its ramp: that is not a slip
        end = min(end, start + int(p.tangential_ramp_s * 1e9))
    a, b = np.searchsorted(s.ft_t, start, side="right"), np.searchsorted(s.ft_t, end, side="right")
    if b - a < 2:
        return None
    t, f = s.ft_t[a:b], s.force[a:b]
    if tangential:
        asked = np.minimum(p.max_mu, p.tangential_ramp_per_s * (t - start) * 1e-9)
        with np.errstate(invalid="ignore", divide="ignore"):
            ratio = np.where(f[:, 2] > p.loaded_n, np.hypot(f[:, 0], f[:, 1]) / f[:, 2], 0.0)
        bad = (np.abs(f[:, 2] - p.fz_max_n) > FORCE_SLIP_N * p.fz_max_n) | (asked - ratio > FORCE_SLIP_MU)
    else:  # below the ramp's own F_z (a landing's bounce above it is no slip) ...
        asked_n = np.minimum(p.fz_max_n, p.contact_threshold_n + p.normal_ramp_n_per_s * (t - start) * 1e-9)
        bad = f[:, 2] < asked_n - FORCE_SLIP_N * p.fz_max_n
        # ... or off the ground (the probe detector's "off") from some sample to the phase's end, the ramp never
        # near F_zmax: a foot that slid off an edge as the ramp began bore ~1 N until it was lifted, which the first
        # 40 ms of a 60 N/s ramp leave inside the margin above. A foot that bounces off and lands again is loaded
        # after, and one lifted after the plateau (a probe whose tangential ramp is not found) had reached it.
        win = max(1, round(SMOOTH_S / sample_period_s(t)))  # the detector's trailing mean: a scrape's spike is no load
        off = np.convolve(f[:, 2], np.ones(win) / win, mode="full")[: len(f)] < OFF_FRACTION * p.contact_threshold_n
        if off[-1] and f[:, 2].max() < PLATEAU_FRACTION * p.fz_max_n:
            bad[int(np.flatnonzero(~off)[-1]) + 1 if (~off).any() else 0:] = True
    period = sample_period_s(t)
    run = max(1, round(FORCE_SLIP_S / period))
    hits = _runs_ending(bad, run)
    if tangential and len(hits):  # a foot that gave way and then bore the turning ramp again hopped; it did not slip
        recovered = _runs_ending(~bad, max(1, round(FORCE_RECOVER_TURNS / max(p.rotation_hz, 1e-3) / period)))
        if len(recovered):
            hits = hits[hits - run + 1 > recovered[-1]]
    if not len(hits):
        return None
    i = max(0, int(hits[0]) - run + 1)  # the run's first sample
    if tangential:
        joints = _joint_slip(s, start, int(t[i]), p)
        if joints is not None:
            return joints
    direction = float(push_direction(f[max(0, i - 1)]))
    if tangential:  # the slide over the latest SPEED_SPAN_NS, as its speed is read: the leg's give under the
        # turning load (backlash, stiffness) grows with the load, and from the rest before the ramp a foot pushed at
        # μ 1 read that give's direction, 0.12 off
        moved = s.foot[a + i, :2] - s.foot[int(np.searchsorted(s.ft_t, t[i] - SPEED_SPAN_NS)), :2]
        if np.hypot(*moved) >= JOINT_SLIDE_M:
            direction = float(np.arctan2(moved[1], moved[0]))
    return int(t[i]), direction


def _joint_slip(s: _Streams, start: int, t_force: int, p: ProbeProtocol) -> tuple[int, float] | None:
    """The tangential slip the forces found at `t_force`, stamped and aimed as a tracker would have: the tracker's
    rule (find_slip against the rest before the ramp, `slide_reference`) on the joints' foot, from SPEED_SPAN_NS
    before the force's run began (the slide its 10 ms confirm started within one speed span of it) to that run's
    end. The joints misplace the foot by their backlash, which jumps as a joint's torque changes sign, so they
    are read only where the forces say the foot gave way; None where they do not show the slide's crossing inside
    that window (it crossed before it: the leg's give under the load), and the forces' own stamp stands.

    Why: the forces' stamp is where their run began, 2-8 ms after the tracker's crossing, and μ_F at onset reads
    the force's turn up to 30 ms before the stamp, so it moved by up to 0.05; the push's direction at that instant
    aimed it at the wrong turn where the foot slid off an edge across the push (on `blocks`, 1-3 rad off)."""
    lo = int(np.searchsorted(s.ft_t, start - REST_REFERENCE_NS))
    phase = int(np.searchsorted(s.ft_t, start))
    a = max(phase, int(np.searchsorted(s.ft_t, t_force - SPEED_SPAN_NS - int(FORCE_SLIP_S * 1e9))))
    b = int(np.searchsorted(s.ft_t, t_force + int(FORCE_SLIP_S * 1e9), side="right"))
    if phase <= lo or b - a < 2:  # no rest before the ramp to measure from, or no window
        return None
    ref = slide_reference(s.ft_t[lo:b], s.foot[lo:b], start, rested=True)  # one row per sample of the phase
    found = find_slip(s.ft_t[a:b], s.foot[a:b], ref[a - phase:], 1, p)
    if found is None or found[0] == 0:
        return None
    return found[1], found[2]


def _runs_ending(flags: np.ndarray, n: int) -> np.ndarray:
    """The indices at which `n` flags in a row are True (each run's n-th sample and every one after it)."""
    counts = np.convolve(flags.astype(np.int32), np.ones(n, dtype=np.int32), mode="full")[: len(flags)]
    return np.flatnonzero(counts >= n)


def _tracked_slip(s: _Streams, start: int, end: int, p: ProbeProtocol, n: int, last: bool = False,
                  rested: bool = False) -> tuple[int, float] | None:
    """The slip of the tracked foot between `start` and `end` (:func:`contract.probemaths.find_slip`, the
    prober's rule) as (stamp, direction); None if it did not slide."""
    # a frame is stamped with its exposure time and reaches the rig a tick or so later: the frame that
    # showed the slip can carry a time just after the phase ended. A probe's last phase is read REFERENCE_NS
    # on: a foot already sliding as its phase began leaves the phase's mean reference later than it left the
    # first frame, which a prober of another rule (footprobe's before 2026-12-22, another lab's) stopped on;
    # and n frames more, by which a trailing mean of n frames lags the slide
    frame = int(sample_period_s(s.mk_t, fallback_s=0.0) * 1e9)
    end += max(frame, REFERENCE_NS + n * frame if last else 0)
    a, b = np.searchsorted(s.mk_t, start), np.searchsorted(s.mk_t, end, side="right")  # the phase's frames
    if b - a < 2:
        return None
    lo = np.searchsorted(s.mk_t, start - REST_REFERENCE_NS)
    ref = slide_reference(s.mk_t[lo:b], s.centroid[lo:b], start, rested)
    found = find_slip(s.mk_t[a:b], s.centroid[a:b], ref, n, p)
    return None if found is None else (found[1], found[2])


def _forces(s: _Streams, start: int, end: int) -> tuple[np.ndarray, np.ndarray, float]:
    """Contact forces recorded in (start, end], their times and their sample period, s."""
    a, b = np.searchsorted(s.ft_t, start, side="right"), np.searchsorted(s.ft_t, end, side="right")
    period = sample_period_s(s.ft_t[a:b])
    return s.force[a:b], s.ft_t[a:b], period


def _agree(lb: ProbeLabel, tol: float) -> bool:
    if lb.outcome != lb.online_outcome:
        return False
    if lb.outcome in LABELLED:
        return bool(abs(lb.mu_f - lb.online_mu_f) <= tol)
    return True


def format_labels(summary: dict) -> str:
    if not summary["probes"]:
        return f"no probe events in {summary['log']}: nothing to label"
    lines = [f"{summary['probes']} probes: " + ", ".join(f"{v} {k}" for k, v in summary["outcomes"].items() if v)]
    if summary.get("source") == "streams":
        lines.append("found in the streams: the log has no probe events (analysis.detect)")
    else:
        lines.append(f"offline and online agree on {summary['agree']} of {summary['probes']} "
                     f"(outcome, and mu_F within {summary['mu_tolerance']})")
    check = summary.get("streams_check")
    if check:
        lines.append(f"found without the events: {check['found']} of {check['event_probes']} probes "
                     f"({check['extra']} extra), mu_F within {check['within']} for {check['within_count']} of "
                     f"{check['labelled_pairs']}")
    for d in summary["disagreements"]:
        lines.append(f"  probe {d['probe_id']} ({d['foothold_id']}): offline {d['offline'][0]} "
                     f"{_fmt(d['offline'][1])}, online {d['online'][0]} {_fmt(d['online'][1])}"
                     + (f"  [{d['note']}]" if d["note"] else ""))
    return "\n".join(lines)


def _fmt(v: float) -> str:
    return "-" if v is None or not np.isfinite(v) else f"{v:.3f}"


def summary_json(summary: dict) -> str:
    from contract.output import to_json

    return to_json(summary)

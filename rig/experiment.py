"""Probe sessions, terrain scans and the incline experiment (paper §II.D, §IV.B, Fig. 6).

Every run writes one MCAP log through the recorder: the rig configuration, the terrain ground truth
(virtual rig), the scan, every probe's events and all the streams the rig saw.
"""

from __future__ import annotations

import contextlib
import csv
import logging
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from contract.output import check_output, check_recording, save_figure
from contract.pinhole import back_project, depth_metres
from contract.probemaths import RAMP_MEASURED, Outcome, ProbeProtocol, foothold_grid, planar_mu_f
from logformat.header import RecorderConfig
from logformat.messages.session_pb2 import SessionInfo
from logformat.topics import STOPPED_METADATA
from logformat.writer import Recorder
from rig.camera.base import DepthObservation
from rig.config import RigConfig
from rig.live import LiveConfig, check_ports, live_view
from rig.probe import Prober, ProbeResult
from rig.rig import Rig
from rig.session import on_wall_clock, open_rig

log = logging.getLogger(__name__)

REACH_M = 0.10  # |x|, |y| the leg reaches comfortably on any built-in terrain


class SessionStopped(Exception):
    """The session was asked to stop (`probe_session(stop=...)`): its log is closed, with the probes done."""

    def __init__(self, log: Path, probes: int, planned: int) -> None:
        super().__init__(f"stopped after {probes} of {planned} probes; {log} is closed")
        self.log, self.probes, self.planned = log, probes, planned


@dataclass(frozen=True)
class Foothold:
    id: str
    x: float
    y: float


def parse_footholds(spec: str, half_extent: float = REACH_M) -> list[Foothold]:
    """'grid:NxM' over the reachable sample, or a CSV with columns x, y (m, terrain frame) and optional id."""
    if spec.startswith("grid:"):
        try:
            nx, ny = (int(v) for v in spec[5:].lower().split("x"))
        except ValueError:
            raise ValueError(f"foothold grid must look like grid:10x10, got {spec!r}") from None
        if nx < 1 or ny < 1:
            raise ValueError("a foothold grid needs at least 1 x 1")
        return [Foothold(*f) for f in foothold_grid(nx, ny, min(half_extent, REACH_M))]
    path = Path(spec)
    if not path.exists():
        raise ValueError(f"footholds: no file {path} (or use grid:NxM)")
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows or not {"x", "y"} <= set(rows[0]):
        raise ValueError(f"{path}: a foothold CSV needs columns x and y (metres, terrain frame)")
    out = []
    for k, r in enumerate(rows):
        try:
            x, y = float(r["x"]), float(r["y"])  # a short row gives None: TypeError
        except (ValueError, TypeError):
            raise ValueError(f"{path} row {k + 2}: x and y must be numbers, got {dict(r)}") from None
        if not (np.isfinite(x) and np.isfinite(y)):
            raise ValueError(f"{path} row {k + 2}: x and y must be finite, got {x}, {y}")
        out.append(Foothold(r.get("id") or f"f{k:03d}", x, y))
    return out


def surface_height(frames: list[DepthObservation], x: float, y: float, radius: float = 0.02) -> float | None:
    """Highest surface point under the foot from the scan (the foot first touches the top): the 98th percentile
    of the first frame's points within the foot's radius, no DEM needed.

    Only where the approach starts: the probe finds contact by force, descending slowly from
    `approach_clearance_m` above this. Exploration builds a DEM anyway (its features and slopes need one), so
    it targets with the DEM's foot surface (`analysis.dem.foot_surface`), the ball centre's exact height. The
    two agree to a few mm on the built-in terrains; this one is kept for sessions so that their logs and
    labels stay as they were."""
    for frame in frames[:1]:
        z = depth_metres(frame.depth_mm, np.float64)
        pts = back_project(z, frame.K, frame.T_world_camera)
        near = np.hypot(pts[..., 0] - x, pts[..., 1] - y) < radius
        near &= np.isfinite(pts[..., 2])
        if near.sum() > 10:
            return float(np.percentile(pts[..., 2][near], 98))
    return None


def summary(results: list[ProbeResult], sim_time_s: float, wall_time_s: float, log_path: Path) -> dict:
    mu = np.array([r.mu_f for r in results if r.outcome in RAMP_MEASURED and np.isfinite(r.mu_f)])
    outcomes = {k.value: sum(r.outcome == k for r in results) for k in Outcome}
    stats = {"mean": float(mu.mean()), "median": float(np.median(mu)), "min": float(mu.min()),
             "max": float(mu.max())} if len(mu) else {"mean": None, "median": None, "min": None, "max": None}
    retract = max((r.retract_force_max for r in results), default=0.0)
    impact = max((r.slip_impact_force_max for r in results), default=0.0)
    return {"probes": len(results), "outcomes": outcomes, "mu_f": stats, "max_retract_force_n": round(retract, 2),
            "max_slip_impact_force_n": round(impact, 2),
            "sim_time_s": round(sim_time_s, 3),
            "wall_time_s": round(wall_time_s, 3),
            "realtime_factor": round(sim_time_s / wall_time_s, 3) if wall_time_s > 0 else None, "log": str(log_path)}


def format_summary(s: dict) -> str:
    lines = [f"{s['probes']} probes in {s['wall_time_s']:.1f} s wall ({s['sim_time_s']:.1f} s simulated, "
             f"{s['realtime_factor']}x real time) -> {s['log']}", "  outcome          count"]
    lines += [f"  {k:<15} {v:>6}" for k, v in s["outcomes"].items()]
    m = s["mu_f"]
    if m["mean"] is not None:
        lines.append(f"  mu_F: mean {m['mean']:.3f}, median {m['median']:.3f}, min {m['min']:.3f}, max {m['max']:.3f}")
    return "\n".join(lines)


def session_info(cfg: RigConfig, command: str) -> SessionInfo:
    return SessionInfo(rig_kind=cfg.mode, terrain=cfg.sim.terrain if cfg.virtual else "", command=command,
                       seed=cfg.sim.seed)


def recorder_config(cfg: RigConfig, realtime: bool) -> RecorderConfig:
    """The loop writes its own log. On the wall clock with lz4 chunks: closing a zstd chunk holds the GIL
    2-4 ms, lz4 a fraction of that (p99 lateness at 1 kHz 0.22-0.59 ms against 0.87-1.7 ms). In simulated time a
    chunk close costs no deadline, so zstd's smaller files win."""
    return RecorderConfig(compression="lz4" if on_wall_clock(cfg, realtime) else "zstd")


@contextlib.contextmanager
def session_log(cfg: RigConfig, out: Path, command: str, *, realtime: bool = False, live: LiveConfig | None = None,
                force: bool = False) -> Iterator[Recorder]:
    """A session's log and its live view, opened once every input and output has been checked; the log is
    closed (renamed from .partial) whatever ends the session."""
    with Recorder(out, recorder_config(cfg, realtime), rig_config=cfg, session=session_info(cfg, command),
                  force=force, await_connect=True) as rec, live_view(live, rec):
        yield rec


MAX_SESSION_HOURS = 2.0


def check_session_length(probes: int, protocol: ProbeProtocol, max_hours: float = MAX_SESSION_HOURS) -> float:
    """The session's rig time if every probe holds (seconds); refused above `max_hours` with the estimate."""
    if not max_hours > 0:
        raise ValueError(f"the session limit must be a positive number of hours, got {max_hours}")
    estimate = probes * protocol.nominal_probe_s
    if estimate > max_hours * 3600:
        each = protocol.nominal_probe_s
        raise ValueError(f"{probes} probes take up to {estimate / 3600:,.1f} h of rig time ({each:.1f} s each if "
                         f"they hold), more than --max-hours {max_hours:g}; pass a larger --max-hours to run it")
    return estimate


def check_outputs(log_path: Path, force: bool, live: LiveConfig | None, cfg: RigConfig, also: Sequence[Path] = (),
                  inputs: Sequence[Path] = ()) -> None:
    """The session's outputs (none of them one of its `inputs`, nor a file its rig config reads) and live-view
    ports, checked before anything is opened."""
    inputs = [*inputs, *cfg.files()]
    check_recording(log_path, force, inputs)
    for path in also:
        check_output(path, inputs, force)
    if live is not None:
        check_ports(live)


def prepare(rig: Rig) -> None:
    rig.enable()
    rig.tare(100)


def probe_session(cfg: RigConfig, footholds: list[Foothold], out: Path, protocol: ProbeProtocol | None = None,
                  scan_frames: int = 10, realtime: bool = False, progress: bool = True,
                  live: LiveConfig | None = None, force: bool = False,
                  max_hours: float = MAX_SESSION_HOURS, metadata: dict[str, dict[str, str]] | None = None,
                  inputs: Sequence[Path] = (),
                  stop: Callable[[], bool] | None = None) -> tuple[dict, list[ProbeResult]]:
    """Scan, then probe every foothold, into one log. Everything is checked before the log is opened.
    `metadata`: extra records for the log (a campaign's session parameters). `stop`, asked before the scan and
    before each probe (the foot retracted): when it says so, the log closes with the probes done, records
    `STOPPED_METADATA`, and `SessionStopped` is raised."""
    protocol = protocol or ProbeProtocol()
    check_session_length(len(footholds), protocol, max_hours)
    check_outputs(out, force, live, cfg, inputs=inputs)
    start = time.perf_counter()
    results: list[ProbeResult] = []
    with session_log(cfg, out, "probe", realtime=realtime, live=live, force=force) as rec, \
            open_rig(cfg, rec, realtime=realtime) as (rig, _twin):
        rec.add_metadata("footprobe.protocol", {"json": protocol.model_dump_json()})
        for name, data in (metadata or {}).items():
            rec.add_metadata(name, data)
        t0 = rig.clock.now_ns()
        _stop_if_asked(stop, rec, out, 0, len(footholds))
        # scan first, drives off: rendering or grabbing a frame takes longer than the drives' watchdog
        frames = rig.scan(scan_frames) if scan_frames else []
        prepare(rig)
        prober = Prober(rig, protocol)
        bar = tqdm(footholds, desc="probing", unit="probe", disable=not progress, file=sys.stderr)
        for fh in bar:
            rec.check()  # a full disk stops the session between probes, the foot retracted
            _stop_if_asked(stop, rec, out, len(results), len(footholds))
            res = prober.probe(fh.x, fh.y, surface_height(frames, fh.x, fh.y), fh.id)
            results.append(res)
            bar.set_postfix_str(f"{res.outcome} mu_F={res.mu_f:.2f}")
            if res.outcome == "aborted" and protocol.on_abort == "stop":
                log.error("stopping the session after the abort (protocol.on_abort = stop)")
                break
        sim_time = (rig.clock.now_ns() - t0) * 1e-9
    return summary(results, sim_time, time.perf_counter() - start, out), results


def _stop_if_asked(stop: Callable[[], bool] | None, rec: Recorder, out: Path, probes: int, planned: int) -> None:
    if stop is not None and stop():
        rec.add_metadata(STOPPED_METADATA, {"probes": str(probes), "planned": str(planned)})
        raise SessionStopped(out, probes, planned)


def scan_session(cfg: RigConfig, out: Path, frames: int = 30, live: LiveConfig | None = None,
                 force: bool = False, inputs: Sequence[Path] = ()) -> dict:
    if not 1 <= frames <= 10_000:
        raise ValueError(f"a scan takes 1 to 10000 frames, got {frames}")
    check_outputs(out, force, live, cfg, inputs=inputs)
    with session_log(cfg, out, "scan", live=live, force=force) as rec, open_rig(cfg, rec) as (rig, _):
        got = rig.scan(frames)
        rec.check()
    valid = float(np.mean([np.mean(f.depth_mm > 0) for f in got])) if got else 0.0
    return {"frames": len(got), "valid_fraction": round(valid, 4), "log": str(out)}


def incline_mu(alpha_rad: float, mu_f: np.ndarray) -> np.ndarray:
    """The paper's friction coefficient of the incline from μ_F measured in robot coordinates."""
    return (np.sin(alpha_rad) + np.cos(alpha_rad) * mu_f) / (np.cos(alpha_rad) - np.sin(alpha_rad) * mu_f)


def incline_experiment(cfg: RigConfig, angles_deg: list[float], cycles: int, out: Path,
                       protocol: ProbeProtocol | None = None, progress: bool = True,
                       live: LiveConfig | None = None, force: bool = False,
                       max_hours: float = MAX_SESSION_HOURS, inputs: Sequence[Path] = ()) -> dict:
    """Fig. 6: the probe repeated `cycles` times on an incline per angle; μ recovered per angle."""
    from contract.terrain import parse_terrain

    protocol = protocol or ProbeProtocol()
    if not angles_deg or cycles < 1:
        raise ValueError("the incline experiment needs at least one angle and one cycle")
    for angle in angles_deg:
        parse_terrain(f"incline:{angle:g}")
    check_session_length(len(angles_deg) * cycles, protocol, max_hours)
    png = out.with_suffix(".png")
    check_outputs(out, force, live, cfg, also=[png], inputs=inputs)
    per_angle: dict[float, list[ProbeResult]] = {}
    epoch = time.time_ns()
    with session_log(cfg, out, "incline", live=live, force=force) as rec:
        rec.add_metadata("footprobe.protocol", {"json": protocol.model_dump_json()})
        for angle in angles_deg:
            c = cfg.model_copy(update={"sim": cfg.sim.model_copy(update={"terrain": f"incline:{angle:g}"})})
            # one log, several simulations: each starts where the last one's simulated time ended
            with open_rig(c, rec, epoch_ns=epoch) as (rig, _twin):
                prepare(rig)
                prober = Prober(rig, protocol, probes_before=sum(len(r) for r in per_angle.values()))
                bar = tqdm(range(cycles), desc=f"incline {angle:g} deg", unit="probe", disable=not progress,
                           file=sys.stderr)
                per_angle[angle] = []
                for k in bar:
                    rec.check()
                    per_angle[angle].append(prober.probe(0.0, 0.0, 0.0, f"incline{angle:g}_{k:03d}"))
                epoch = rig.clock.now_ns() + 1_000_000
    return _incline_report(cfg.sim.friction, per_angle, png, force)


def _incline_report(friction: float, per_angle: dict[float, list[ProbeResult]], png: Path, force: bool) -> dict:
    angles = []
    for angle, results in per_angle.items():
        mu_f = np.array([r.mu_f for r in results if r.outcome in RAMP_MEASURED and np.isfinite(r.mu_f)])
        mu = incline_mu(np.radians(angle), mu_f) if len(mu_f) else np.array([])
        q1, q3 = np.percentile(mu_f, [25, 75]) if len(mu_f) else (np.nan, np.nan)
        iqr = q3 - q1
        outliers = int(np.sum((mu_f < q1 - 1.5 * iqr) | (mu_f > q3 + 1.5 * iqr))) if len(mu_f) else 0
        angles.append({"angle_deg": angle, "cycles": len(results),
                       "mu_f_median": float(np.median(mu_f)) if len(mu_f) else None,
                       "mu_f_iqr": float(iqr) if len(mu_f) else None,
                       "mu_median": float(np.median(mu)) if len(mu) else None, "outliers": outliers,
                       "expected_mu_f": float(planar_mu_f(friction, np.radians(angle))),
                       "outcomes": {k.value: sum(r.outcome == k for r in results) for k in Outcome},
                       "mu_f_values": mu_f.round(4).tolist()})
    _boxplot(friction, angles, png, force)
    return {"friction": friction, "angles": angles, "plot": str(png)}


def _boxplot(friction: float, angles: list[dict], png: Path, force: bool) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 3.8), dpi=110)
    data = [a["mu_f_values"] or [np.nan] for a in angles]
    labels = [f"{a['angle_deg']:g}" for a in angles]
    ax.boxplot(data, tick_labels=labels, flierprops={"marker": "x"})
    mu_line = [a["mu_median"] if a["mu_median"] is not None else np.nan for a in angles]
    ax.plot(range(1, len(angles) + 1), mu_line, "k--", lw=1, label="recovered μ (median)")
    ax.axhline(friction, color="tab:red", lw=0.8, label=f"simulated μ = {friction}")
    ax.set_xlabel("incline angle (deg)")
    ax.set_ylabel("μ_F")
    ax.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, png, force=force)

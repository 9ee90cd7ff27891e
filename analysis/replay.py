"""Replay logs in rerun.

:func:`replay` logs a whole session through the rerun SDK with a blueprint: the leg in 3-D from the
logged joint angles and the model, the tracked foot and markers, measured and commanded force arrows,
F/T and joint plots (at display rate: :func:`envelope`), the depth frames as 16-bit PNG ``EncodedDepthImage``
(with their meter scale) under the pinhole camera,
the DEM as a height-coloured mesh with its point cloud, the probe targets coloured by μ_F (offline labels)
and, given a prediction, the cluster and μ_F maps. The timeline ``time`` is the log's acquisition time.

rerun's own MCAP importer (:func:`mcap_to_rrd`) stays available: it maps the Foxglove streams natively
but shows our own messages only as opaque structs. It exits 0 even when it fails and then writes an
empty recording, so its output is checked.
"""

from __future__ import annotations

import os
import subprocess
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from analysis.prediction import read_prediction
from contract.errors import LogError
from contract.pinhole import to_millimetres
from contract.terrain import grid_triangles
from contract.viewer import FORCE_SCALE_M_PER_N, TIMELINE, blueprint, rerun_executable, start_viewer
from logformat.reader import Log

if TYPE_CHECKING:
    import rerun as rr
    from rerun import RecordingStream

    from analysis.dem import Dem

# A display-rate replay (the default) is what a viewer can draw: every 1 kHz stream at full rate made a 100-probe
# recording 85 MB, which the web viewer took about a minute to draw in headless Chromium (software rendering,
# where each frame's geometry costs). The plots get DISPLAY_HZ rows per second, two per bin of 2 / DISPLAY_HZ
# holding each channel's minimum and maximum in the bin, so no peak, and no probe's extreme, is lost.
DISPLAY_HZ = 100.0
TRAJECTORY_HZ = 50.0  # leg pose, force arrows and markers, at full rate (--full-rate)
DISPLAY_TRAJECTORY_HZ = 25.0  # ... and at display rate: scrubbing looks the same, half the 3-D rows


@dataclass(frozen=True)
class Detail:
    """How much of a session a replay draws; `Detail.display()` unless `--full-rate`."""

    full_rate: bool  # the plots: every sample, or `envelope`
    trajectory_hz: float
    depth_step: int  # every n-th depth pixel (each frame is a point cloud in the 3-D view)
    mesh_step_mm: int  # the DEM's mesh: a vertex every n cells
    point_step: int  # the DEM's point cloud: every n-th valid cell

    @classmethod
    def display(cls) -> Detail:
        # every 4th depth pixel: 160x120, about the depth panel's size on a laptop screen
        return cls(False, DISPLAY_TRAJECTORY_HZ, 4, 4, 16)

    @classmethod
    def full(cls) -> Detail:
        return cls(True, TRAJECTORY_HZ, 1, 2, 4)


def mcap_to_rrd(mcap: str | os.PathLike[str], rrd: str | os.PathLike[str], force: bool = False) -> Path:
    """rerun's own MCAP importer; the .rrd is written whole or not at all."""
    from contract.output import atomic_output, check_output

    Log.open(mcap).close()  # a clear error for truncated or foreign files before rerun sees them
    rrd = check_output(rrd, [mcap], force)
    env = os.environ | {"RERUN_ANALYTICS": "false"}
    with atomic_output(rrd, [mcap], force) as tmp:
        cmd = [rerun_executable(), "mcap", "convert", "-o", str(tmp.resolve()), "--", str(Path(mcap).resolve())]
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
        if proc.returncode != 0 or tmp.stat().st_size < 1024:
            tail = (proc.stderr or proc.stdout).strip().splitlines()[-5:]
            raise LogError(f"rerun could not convert {mcap}: " + " | ".join(tail))
    return rrd


# -- the SDK replay ------------------------------------------------------------------------------------
def replay(log_path: str | Path, save: str | Path | None = None, prediction: str | Path | None = None,
           spawn: bool = False, force: bool = False, full_rate: bool = False) -> Path | None:
    """Log the session to rerun: into `save` (an .rrd, written whole or not at all), or to a spawned viewer.
    The plots are at display rate (`envelope`), or every sample with `full_rate`."""
    os.environ.setdefault("RUST_LOG", "off")  # rerun's own error lines would repeat what LogError says in one
    import rerun as rr

    from contract.output import atomic_output, check_output

    with Log.open(log_path) as log:  # every input is checked before an output exists
        maps = read_prediction(prediction) if prediction is not None else None
        inputs = [log_path] + ([prediction] if prediction is not None else [])
        rec = rr.RecordingStream("footprobe", recording_id=Path(log_path).stem)
        layout = blueprint(explore="/explore/choices" in log.topics)
        if save is None:
            if spawn:
                rec.spawn(default_blueprint=layout)
            _stream(rec, log, maps, Detail.full() if full_rate else Detail.display())
            return None
        save = check_output(save, inputs, force)
        with atomic_output(save, inputs, force) as tmp:
            try:
                rec.save(tmp, default_blueprint=layout)
            except RuntimeError as exc:  # rerun's error names the OS error
                raise LogError(f"cannot write {save}: {exc}") from None
            _stream(rec, log, maps, Detail.full() if full_rate else Detail.display())
            if tmp.stat().st_size == 0:
                raise LogError(f"rerun wrote nothing to {save}")
    return save


def _stream(rec: RecordingStream, log: Log, maps: dict[str, np.ndarray] | None, detail: Detail) -> None:
    _log_session(rec, log, maps, _Plots(rec, detail))
    try:
        rec.flush()  # a failed write (full disk, file gone) surfaces here
    except RuntimeError as exc:
        raise LogError(f"rerun could not write the recording: {exc}") from None
    finally:
        rec.disconnect()


def _times(t_ns: np.ndarray) -> rr.TimeColumn:
    import rerun as rr

    return rr.TimeColumn(TIMELINE, timestamp=np.asarray(t_ns, dtype="datetime64[ns]"))


def envelope(t_ns: np.ndarray, values: np.ndarray, hz: float = DISPLAY_HZ) -> tuple[np.ndarray, np.ndarray]:
    """A display-rate copy of a time series: `hz` rows per second at most. Per bin of 2 / `hz` seconds, two
    rows: each channel's minimum and maximum in the bin, in the order they occurred, at the bin's first and
    last sample times. A line through them covers what the full-rate line covers at any zoom coarser than a
    bin, and every extreme (a probe's peak force, a joint's limit) is a value the series really had."""
    t = np.asarray(t_ns, dtype=np.int64)
    v = np.asarray(values, dtype=float)
    flat = v.ndim == 1
    v = v[:, None] if flat else v
    if len(t) == 0:
        return t, v[:, 0] if flat else v
    bins = (t - t[0]) // int(2e9 / hz)
    starts = np.flatnonzero(np.r_[True, bins[1:] != bins[:-1]])
    ends = np.r_[starts[1:], len(t)] - 1
    of = np.repeat(np.arange(len(starts)), np.diff(np.r_[starts, len(t)]))[:, None]
    lo, hi = np.fmin.reduceat(v, starts, axis=0), np.fmax.reduceat(v, starts, axis=0)  # NaN only if all NaN
    idx = np.broadcast_to(np.arange(len(t))[:, None], v.shape)
    last = np.iinfo(np.int64).max
    at_lo = np.minimum.reduceat(np.where(v == lo[of[:, 0]], idx, last), starts, axis=0)
    at_hi = np.minimum.reduceat(np.where(v == hi[of[:, 0]], idx, last), starts, axis=0)
    rising = at_lo <= at_hi
    rows = np.empty((2 * len(starts), v.shape[1]))
    rows[0::2], rows[1::2] = np.where(rising, lo, hi), np.where(rising, hi, lo)
    times = np.empty(2 * len(starts), dtype=np.int64)
    times[0::2], times[1::2] = t[starts], t[ends]
    return times, rows[:, 0] if flat else rows


class _Plots:
    """The time-series plots, with the replay's `Detail`: each series at display rate (`envelope`), or every
    sample."""

    def __init__(self, rec: RecordingStream, detail: Detail) -> None:
        self.rec, self.detail = rec, detail

    def send(self, path: str, t_ns: np.ndarray, values: np.ndarray, names: list[str] | None = None) -> None:
        import rerun as rr

        if not self.detail.full_rate:
            t_ns, values = envelope(t_ns, values)
        self.rec.send_columns(path, indexes=[_times(t_ns)], columns=rr.Scalars.columns(scalars=values))
        if names is not None:
            self.rec.log(path, rr.SeriesLines(names=names), static=True)


def _log_session(rec: RecordingStream, log: Log, maps: dict[str, np.ndarray] | None, plots: _Plots) -> None:
    import rerun as rr

    detail = plots.detail

    rec.log("/world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    topics = log.topics
    if "/ft/wrench" in topics:
        _log_wrench(log, plots)
    if "/drives/state" in topics:
        _log_leg(rec, log, *_joint_series(log, plots), plots, detail.trajectory_hz)
    if "/tracker/markers" in topics:
        _log_markers(rec, log, detail.trajectory_hz)
    if "/probe/force_command" in topics:
        fc = log.series("/probe/force_command")
        plots.send("/plots/contact/command", fc["t_ns"], np.stack([fc["fx"], fc["fy"], fc["fz"]], axis=-1),
                   ["cmd x", "cmd y", "cmd z"])
    if "/depth/image" in topics:
        _log_depth(rec, log, detail)
    _log_probes(rec, log)
    if "/explore/choices" in topics:
        _log_choices(rec, log)
    if maps is not None:
        _log_prediction(rec, maps)


def _log_wrench(log: Log, plots: _Plots) -> None:
    ft = log.series("/ft/wrench", ("fx", "fy", "fz", "tx", "ty", "tz"))
    plots.send("/plots/force", ft["t_ns"], np.stack([ft["fx"], ft["fy"], ft["fz"]], axis=-1), ["Fx", "Fy", "Fz"])
    plots.send("/plots/torque", ft["t_ns"], np.stack([ft["tx"], ft["ty"], ft["tz"]], axis=-1), ["Tx", "Ty", "Tz"])


def _joint_series(log: Log, plots: _Plots) -> tuple[np.ndarray, np.ndarray]:
    from analysis.labels import joint_angles
    from contract.leg import JOINTS

    st = log.series("/drives/state", ("joint", "position", "torque"))
    joints = st["joint"].astype(str)
    t0 = st["t_ns"][joints == JOINTS[0]]
    q = joint_angles(st, t0, log.path)
    for j in JOINTS:
        m = joints == j
        plots.send(f"/plots/joints/{j}/position", st["t_ns"][m], st["position"][m])
        plots.send(f"/plots/joints/{j}/torque", st["t_ns"][m], st["torque"][m])
    return t0, q


def _decimate(t: np.ndarray, hz: float) -> np.ndarray:
    if len(t) < 2:
        return np.arange(len(t))
    step = max(1, int(round(1e9 / hz / max(np.median(np.diff(t)), 1))))
    return np.arange(0, len(t), step)


def _log_leg(rec: RecordingStream, log: Log, t: np.ndarray, q: np.ndarray, plots: _Plots, hz: float) -> None:
    """The kinematic chain (base, hip, knee, F/T, foot) and the ball, from the joint angles and the model;
    with the contact force measured by the F/T (world frame) as an arrow at the foot."""
    import rerun as rr

    from contract.leg import FOOT_RADIUS, chain_points, contact_force

    idx = _decimate(t, hz)
    strips = chain_points(q[idx])
    feet = strips[:, -1]
    times = _times(t[idx])
    rec.send_columns("/world/leg/links", indexes=[times],
                     columns=rr.LineStrips3D.columns(strips=[[s] for s in strips]).partition([1] * len(strips)))
    rec.send_columns("/world/leg/foot", indexes=[times],
                     columns=rr.Points3D.columns(positions=feet).partition([1] * len(feet)))
    rec.log("/world/leg/foot", rr.Points3D.from_fields(radii=[FOOT_RADIUS], colors=[(40, 40, 40)]), static=True)
    rec.log("/world/leg/links", rr.LineStrips3D.from_fields(radii=[0.006], colors=[(90, 120, 200)]), static=True)
    if "/ft/wrench" not in log.topics:
        return
    ft = log.series("/ft/wrench", ("fx", "fy", "fz"))
    ft_i = np.clip(np.searchsorted(ft["t_ns"], t[idx]), 0, len(ft["t_ns"]) - 1)
    sensor = np.stack([ft["fx"], ft["fy"], ft["fz"]], axis=-1)
    forces = contact_force(q[idx], sensor[ft_i])
    rec.send_columns("/world/leg/contact_force", indexes=[times], columns=rr.Arrows3D.columns(
        origins=feet - [0, 0, FOOT_RADIUS], vectors=forces * FORCE_SCALE_M_PER_N).partition(
        [1] * len(feet)))
    rec.log("/world/leg/contact_force", rr.Arrows3D.from_fields(colors=[(220, 60, 60)]), static=True)
    all_f = contact_force(q[np.minimum(np.searchsorted(t, ft["t_ns"]), len(t) - 1)], sensor)
    plots.send("/plots/contact/measured", ft["t_ns"], all_f, ["F x", "F y", "F z"])
    if "/probe/force_command" in log.topics:
        fc = log.series("/probe/force_command")
        j = _decimate(fc["t_ns"], hz)
        foot_at = feet[np.clip(np.searchsorted(t[idx], fc["t_ns"][j]), 0, len(idx) - 1)]
        # the command is the force the foot applies: the arrow shows the reaction it asks of the ground
        cmd = -np.stack([fc["fx"][j], fc["fy"][j], fc["fz"][j]], axis=-1)
        rec.send_columns("/world/leg/commanded_force", indexes=[_times(fc["t_ns"][j])], columns=rr.Arrows3D.columns(
            origins=foot_at - [0, 0, FOOT_RADIUS], vectors=cmd * FORCE_SCALE_M_PER_N).partition([1] * len(j)))
        rec.log("/world/leg/commanded_force", rr.Arrows3D.from_fields(colors=[(60, 180, 90)]), static=True)


def _log_markers(rec: RecordingStream, log: Log, hz: float) -> None:
    import rerun as rr

    from analysis.labels import MARKER_COLUMNS

    mk = log.series("/tracker/markers", MARKER_COLUMNS)
    frames, start, count = np.unique(mk["t_ns"], return_index=True, return_counts=True)
    pos = np.stack([mk["x"], mk["y"], mk["z"]], axis=-1)
    keep = _decimate(frames, hz)
    rows = (np.concatenate([np.arange(int(start[k]), int(start[k] + count[k])) for k in keep]) if len(keep)
            else np.empty(0, int))
    rows = rows[mk["visible"][rows].astype(bool)]
    lengths = np.bincount(np.searchsorted(frames[keep], mk["t_ns"][rows]), minlength=len(keep))
    rec.send_columns("/world/tracker/markers", indexes=[_times(frames[keep])],
                     columns=rr.Points3D.columns(positions=pos[rows]).partition(lengths))
    rec.log("/world/tracker/markers", rr.Points3D.from_fields(radii=[0.003], colors=[(250, 200, 0)]), static=True)
    path = foot_trajectory(mk, hz)
    rec.log("/world/tracker/foot_trajectory", rr.LineStrips3D([path], radii=[0.0008],
                                                              colors=[(250, 140, 0)]), static=True)


def foot_trajectory(markers: Mapping[str, np.ndarray], hz: float | None = None) -> np.ndarray:
    """The tracked foot's path from a `/tracker/markers` series: the marker centroid of every frame in which all
    markers are visible, as the probe and the labels use it (an occluded marker's row carries a stale position);
    at most `hz` points per second if given."""
    from analysis.labels import marker_centroids

    t, path = marker_centroids(markers)
    return path if hz is None else path[_decimate(t, hz)]


def _log_depth(rec: RecordingStream, log: Log, detail: Detail) -> None:
    """Depth frames as 16-bit PNG depth images in mm (meter = 1000) under the camera's pinhole and pose; the DEM built
    from them as a mesh and its cells as a point cloud, and as a 2-D height map."""
    import rerun as rr

    from analysis.dem import dem_from_log

    frames = 0
    for frame in log.depth_frames():
        frames += 1
        rec.set_time(TIMELINE, timestamp=np.datetime64(frame.t_ns, "ns"))
        T = frame.T_world_camera
        rec.log("/world/depth_camera", rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]))
        depth, K = _every(frame.depth_m, frame.K, detail.depth_step)
        h, w = depth.shape
        rec.log("/world/depth_camera", rr.Pinhole(image_from_camera=K, resolution=[w, h],
                                                  camera_xyz=rr.ViewCoordinates.RDF, image_plane_distance=0.1))
        rec.log("/world/depth_camera/depth", rr.EncodedDepthImage(_png(to_millimetres(depth)),
                                                                  media_type="image/png", meter=1000.0,
                                                                  point_fill_ratio=0.3))
    rec.reset_time()
    if frames:
        _log_dem(rec, dem_from_log(log.path), detail)


def _every(depth: np.ndarray, K: np.ndarray, step: int) -> tuple[np.ndarray, np.ndarray]:
    """Every `step`-th pixel of a depth image, and the intrinsics of that coarser image: pixel (j, i) is the
    original's (step j, step i), centres at integer coordinates as `contract.pinhole` has them."""
    if step == 1:
        return depth, K
    return depth[::step, ::step], np.diag([1.0 / step, 1.0 / step, 1.0]) @ K


def _png(depth_mm: np.ndarray) -> bytes:
    """16-bit PNG: lossless, and a scan's frame is ~17x smaller than raw (36 kB instead of 614 kB at 640x480),
    which the web viewer streams in a fraction of the time."""
    import io

    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(depth_mm).save(buf, format="PNG")
    return buf.getvalue()


def _log_dem(rec: RecordingStream, dem: Dem, detail: Detail) -> None:
    import rerun as rr

    X, Y = np.meshgrid(*dem.axes())
    H = dem.heights
    ok = np.isfinite(H)
    stride = detail.mesh_step_mm  # a coarser mesh than the DEM is plenty to look at
    Hs, Xs, Ys = H[::stride, ::stride], X[::stride, ::stride], Y[::stride, ::stride]
    ny, nx = Hs.shape
    verts = np.stack([Xs, Ys, np.nan_to_num(Hs, nan=np.nanmin(H))], axis=-1).reshape(-1, 3)
    quads = grid_triangles(ny, nx)
    valid = np.isfinite(Hs).ravel()
    quads = quads[valid[quads].all(axis=1)]
    rec.log("/world/dem/mesh", rr.Mesh3D(vertex_positions=verts, triangle_indices=quads,
                                         vertex_colors=_colormap(Hs.ravel(), "terrain")), static=True)
    pts = np.stack([X[ok], Y[ok], H[ok]], axis=-1)[::detail.point_step]
    rec.log("/world/dem/points", rr.Points3D(pts, radii=[0.0004], colors=[(120, 120, 120)]), static=True)
    rec.log("/maps/dem", rr.Image(_colormap(H, "terrain").reshape(*H.shape, 4)[::-1]), static=True)


def _log_probes(rec: RecordingStream, log: Log) -> None:
    """Probe targets at their contact height, coloured by the offline μ_F (grey: no label)."""
    import rerun as rr

    from analysis.labels import label_log
    from contract.probemaths import LABELLED

    if "/probe/events" not in log.topics:
        return
    labels, _ = label_log(log.path)
    if not labels:
        return
    pos = np.array([[lb.target_x, lb.target_y, lb.target_z] for lb in labels])
    mu = np.array([lb.mu_f if lb.outcome in LABELLED else np.nan for lb in labels])
    text = [f"{lb.foothold_id}: {lb.outcome} μF={lb.mu_f:.2f}" for lb in labels]
    rec.log("/world/probes", rr.Points3D(pos, radii=[0.003], colors=_colormap(mu, "RdYlGn", 0.0, 1.0), labels=text,
                                         show_labels=False), static=True)
    for lb in labels:
        if lb.t_end_ns:
            rec.set_time(TIMELINE, timestamp=np.datetime64(lb.t_end_ns, "ns"))
            rec.log("/events", rr.TextLog(f"probe {lb.probe_id} {lb.foothold_id}: {lb.outcome}, μ_F {lb.mu_f:.3f}"
                                          + (f" ({lb.note})" if lb.note else "")))
    rec.reset_time()


def _log_choices(rec: RecordingStream, log: Log) -> None:
    """An exploration's targets in the order they were chosen, coloured by the strategy's score: at each
    choice, every target so far and the path through them (scrub the timeline to watch the order)."""
    import rerun as rr

    choices = [msg for _, _, msg in log.messages("/explore/choices")]
    if not choices:
        return
    pos = np.array([[c.target_x, c.target_y, c.target_z] for c in choices])
    scores = np.array([c.score for c in choices])
    colors = _colormap(scores, "viridis")
    text = [f"{c.index}: {c.foothold_id} ({c.strategy}, score {c.score:.3g})" for c in choices]
    for k, c in enumerate(choices):
        rec.set_time(TIMELINE, timestamp=np.datetime64(c.timestamp.ToNanoseconds(), "ns"))
        rec.log("/world/explore/targets", rr.Points3D(pos[:k + 1], radii=[0.004], colors=colors[:k + 1],
                                                      labels=text[:k + 1], show_labels=False))
        rec.log("/world/explore/path", rr.LineStrips3D([pos[:k + 1]], radii=[0.0008], colors=[(255, 255, 255, 160)]))
        rec.log("/events", rr.TextLog(f"explore {text[k]}: predicted μ_F {c.predicted_mu_f:.3f}, "
                                      f"{1e3 * c.decision_time_s:.1f} ms to choose"))
    if "/explore/progress" in log.topics:
        p = dict(log.series("/explore/progress", ("mae", "mae_holdout", "interval_half_width")))
        # a log from before the interval reads 0 (proto3's default); infinite: too few labels for one yet
        half = p.pop("interval_half_width")
        p["interval"] = np.where(np.isfinite(half) & (half > 0), half, np.nan)
        for key, name in (("mae", "MAE of the predicted map"), ("mae_holdout", "MAE on the held-out footholds"),
                          ("interval", "half-width of the 90% interval")):
            if np.isfinite(p[key]).any():
                rec.send_columns(f"/plots/explore/{key}", indexes=[_times(p["t_ns"])],
                                 columns=rr.Scalars.columns(scalars=p[key]))
                rec.log(f"/plots/explore/{key}", rr.SeriesLines(names=[name]), static=True)
    rec.reset_time()


def _log_prediction(rec: RecordingStream, d: dict[str, np.ndarray]) -> None:
    import rerun as rr

    if "mu_map" not in d:
        return
    mu, cluster = d["mu_map"], d["cluster_map"]
    rec.log("/maps/prediction", rr.Image(_colormap(mu, "RdYlGn", 0.0, 1.0).reshape(*mu.shape, 4)[::-1]), static=True)
    unknown = d["unknown"] if "unknown" in d else ~np.isfinite(mu)
    rec.log("/maps/prediction/unknown", rr.AnnotationContext([(1, "unknown", (90, 90, 90, 255))]), static=True)
    rec.log("/maps/prediction/unknown", rr.SegmentationImage(unknown.astype(np.uint8)[::-1], opacity=0.6),
            static=True)
    rec.log("/maps/clusters", rr.AnnotationContext([(0, "unknown", (90, 90, 90, 255))]), static=True)
    rec.log("/maps/clusters", rr.SegmentationImage(np.where(cluster >= 0, cluster + 1, 0).astype(np.uint16)[::-1]),
            static=True)


def _colormap(values: np.ndarray, name: str, lo: float | None = None, hi: float | None = None) -> np.ndarray:
    """RGBA uint8 per value; NaN -> transparent grey."""
    import matplotlib

    v = np.asarray(values, dtype=float).ravel()
    ok = np.isfinite(v)
    lo = np.nanmin(v) if lo is None and ok.any() else (lo or 0.0)
    hi = np.nanmax(v) if hi is None and ok.any() else (hi if hi is not None else 1.0)
    norm = np.clip((np.nan_to_num(v, nan=lo) - lo) / max(hi - lo, 1e-12), 0, 1)
    rgba = (matplotlib.colormaps[name](norm) * 255).astype(np.uint8)
    rgba[~ok] = (128, 128, 128, 60)
    return rgba


def replay_and_view(log: str | Path, save: str | Path | None = None, prediction: str | Path | None = None,
                    force: bool = False, *, serve: bool = False, web_port: int = 9090, grpc_port: int = 9876,
                    full_rate: bool = False, say: Callable[[str], None] = print) -> int:
    """`footprobe replay`: the recording into `save`, and/or into a viewer (the native one where there is a
    display, the web viewer with `serve`) that lives as long as this call; returns the viewer's exit status."""
    import tempfile

    from contract.viewer import check_ports, web_viewer_url

    display = bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    viewing = serve or (display and not save)
    if not (viewing or save):
        raise ValueError("no display: write the recording with --save FILE.rrd (then `rerun FILE.rrd` where there "
                         "is one), or use --serve for the web viewer")
    if serve:  # before the replay's minutes of work, not after
        check_ports("127.0.0.1", {"--web-port": web_port, "--grpc-port": grpc_port}, "web viewer")
    with tempfile.TemporaryDirectory(prefix="footprobe-replay-") as scratch:
        # without --save the recording is only for the viewer: it lives as long as the viewer does
        rrd = Path(save) if save else Path(scratch) / (Path(log).stem + ".rrd")
        replay(log, save=rrd, prediction=prediction, force=force, full_rate=full_rate)
        if save:
            say(f"rerun recording -> {rrd}")
        if not viewing:
            return 0
        viewer = open_viewer(rrd, serve=serve, web_port=web_port, grpc_port=grpc_port)
        if serve:
            say(f"web viewer (localhost only): {web_viewer_url('127.0.0.1', web_port, grpc_port)}\nCtrl-C stops")
        try:
            return viewer.wait()
        finally:  # Ctrl-C or SIGTERM: the viewer goes with us (and with SIGKILL: PR_SET_PDEATHSIG)
            if viewer.poll() is None:
                viewer.terminate()
                try:
                    viewer.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    viewer.kill()


def open_viewer(rrd: Path, serve: bool = False, web_port: int = 9090, grpc_port: int = 9876) -> subprocess.Popen:
    """The rerun viewer on a recording, bound to localhost only (rerun's default is 0.0.0.0); it dies with us."""
    return start_viewer("127.0.0.1", grpc_port, web_port if serve else None, files=[rrd])

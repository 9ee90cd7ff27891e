"""The probe's maths, shared by the online prober (`rig.probe`) and the offline labeller (`analysis.labels`):
the protocol's thresholds, μ_F from contact forces, slip from tracked positions, the outcome names.

numpy and pydantic only: the analysis imports it without the device stack.
"""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path
from typing import cast

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from contract.configfile import load_toml

MAX_GRID_FOOTHOLDS = 10_000  # 100 x 100: hours of probing, beyond any session's --max-hours


def foothold_grid(nx: int, ny: int, half_extent: float) -> list[tuple[str, float, float]]:
    """The footholds of `grid:NxM`, (id, x, y) over ±half_extent in the probe order (along x, then y): shared by
    `probe --footholds grid:NxM` and the exploration's grid baseline."""
    if nx * ny > MAX_GRID_FOOTHOLDS:
        raise ValueError(f"a foothold grid holds at most {MAX_GRID_FOOTHOLDS} footholds (100x100), got {nx}x{ny}")
    xs = np.linspace(-half_extent, half_extent, nx) if nx > 1 else np.zeros(1)
    ys = np.linspace(-half_extent, half_extent, ny) if ny > 1 else np.zeros(1)
    return [(f"g{i:02d}_{j:02d}", float(x), float(y)) for j, y in enumerate(ys) for i, x in enumerate(xs)]


PEAK_WINDOW_S = 0.01  # μ_F is the peak of |F_T|/F_z means over this window (10 ms: a few F/T samples' noise)
HELD_S = 0.2  # a ramp that reached max_mu holds it this long before the probe calls the foothold held
LOADED_FRACTION = 0.5  # |F_T|/F_z counts only while F_z exceeds this fraction of the plateau F_zmax


def sample_period_s(t_ns: np.ndarray, fallback_s: float = 1e-3) -> float:
    """A stream's sample period (s) from its stamps, robust to what drivers do to them: the median over spans
    of 60 samples, so stamps repeated in twos, threes, fours, fives or sixes (some drivers stamp a burst of
    records alike) give the true rate, a lost record moves it by 1/60 at most, and it is never 0. `fallback_s`
    for fewer than 2 samples or stamps that do not advance."""
    t = np.asarray(t_ns, dtype=np.int64)
    if len(t) < 2:
        return fallback_s
    m = min(60, len(t) - 1)
    period = float(np.median(t[m:] - t[:-m])) / m * 1e-9
    if period <= 0:
        period = float(t[-1] - t[0]) / (len(t) - 1) * 1e-9
    return period if period > 0 else fallback_s


def peak_window(period_s: float) -> int:
    """Samples in a :data:`PEAK_WINDOW_S` mean at sample period `period_s` (at least one)."""
    return max(1, round(PEAK_WINDOW_S / period_s))


CONTROL_PERIOD_S = 1e-3  # the rig's control tick unless its config says otherwise (rig.config: drives.sync_period_s)


class ProbeProtocol(BaseModel):
    """Every threshold and rate of a probe; the paper's values where it gives them (F_zmax = 25 N)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    @classmethod
    def load(cls, path: str | Path) -> ProbeProtocol:
        """A protocol from its TOML file (`footprobe probe --protocol P.toml`): the fields above, by name."""
        return load_toml(cls, path)

    contact_threshold_n: float = Field(3.0, gt=0, description="F_z that counts as contact")
    fz_max_n: float = Field(25.0, gt=0, le=290, description="normal force of the tangential phase (paper: 25 N; "
                                                                 "the Mini45 reads up to 290 N)")
    settle_s: float = Field(0.15, ge=0, le=10, description="hold the contact force this long before the normal ramp")
    normal_ramp_n_per_s: float = Field(60.0, gt=0, le=10_000)
    tangential_ramp_per_s: float = Field(0.25, gt=0, le=100, description="growth of |F_T|/F_z per second")
    rotation_hz: float = Field(5.0, ge=0, le=50, description="turns per second of the F_T direction (at most 50: "
                                                                  "10 control ticks a turn at 500 Hz)")
    start_direction_rad: float = 0.0
    max_mu: float = Field(1.2, gt=0, le=10, description="the foothold held if |F_T|/F_z reaches this")
    slip_distance_m: float = Field(0.003, gt=0, description="tracked foot displacement that is a slip")
    slip_speed_m_s: float = Field(0.03, gt=0, description="tracked foot speed that is a slip")
    approach_speed_m_s: float = Field(0.04, gt=0, le=1.0)
    approach_clearance_m: float = Field(0.015, gt=0, description="start the approach this far above the surface")
    hover_height_m: float = Field(0.14, description="swing height (world z of the foot centre) without a map")
    max_approach_m: float = Field(0.16, gt=0, description="descent without contact before giving up")
    swing_speed_rad_s: float = Field(3.0, gt=0, le=20)
    swing_lift_m: float = Field(0.03, ge=0, description="the swing rises this much above start and target")
    force_limit_n: float = Field(150.0, gt=0, description="any |F| above this aborts (Mini45: 290 N range)")
    ft_timeout_s: float = Field(0.05, gt=0, description="no F/T record for this long: the stream is lost")
    can_timeout_s: float = Field(0.05, gt=0, description="no TPDO from a drive for this long: the bus is lost")
    max_ft_lost: int = Field(20, ge=0, description="F/T records missing (sequence gaps) in one probe before aborting")
    tracker_timeout_s: float = Field(0.05, gt=0, description="tangential phase without tracking for this long")
    phase_timeout_s: float = Field(15.0, gt=0, le=120, description="no phase of a probe lasts longer")
    retract_force_limit_n: float | None = Field(
        None, gt=0, description="bound on the foot force while retracting (default and maximum: 2 F_zmax)")
    retract_clearance_m: float = Field(0.01, gt=0, description="lift this far along the contact normal first")
    retract_speed_m_s: float = Field(0.05, gt=0)
    retract_timeout_s: float = Field(3.0, gt=0, le=30, description="the foot must be clear within this long")
    retract_takeover_s: float = Field(0.01, ge=0, le=0.05, description="a foot falling or bouncing when the slip "
                                      "was detected lands within this long: its impact belongs to the slip")
    joint_limit_margin_rad: float = Field(0.02, ge=0)
    on_abort: str = Field("continue", pattern="^(continue|stop)$")

    @model_validator(mode="after")
    def _contact_below_load(self) -> ProbeProtocol:
        if self.contact_threshold_n >= self.fz_max_n:
            raise ValueError(f"contact_threshold_n = {self.contact_threshold_n} N is not below fz_max_n = "
                             f"{self.fz_max_n} N: contact would never be seen before the full load")
        return self

    @model_validator(mode="after")
    def _retract_bound(self) -> ProbeProtocol:
        if self.retract_force_limit_n is not None and self.retract_force_limit_n > 2 * self.fz_max_n:
            raise ValueError(f"retract_force_limit_n = {self.retract_force_limit_n} N is more than 2 fz_max_n "
                             f"({2 * self.fz_max_n} N): the retract must never load the leg beyond twice the probe")
        return self

    @model_validator(mode="after")
    def _bounded_phases(self) -> ProbeProtocol:
        """Every phase ends within phase_timeout_s (the retract within retract_timeout_s), by construction."""
        slow = {name: s for name, s, limit in self._phase_durations() if s > limit}
        if slow:
            raise ValueError("phases that could not finish in time: " + ", ".join(
                f"{name} takes {s:.3g} s" for name, s in slow.items())
                + f" (phase_timeout_s = {self.phase_timeout_s:g}, retract_timeout_s = {self.retract_timeout_s:g})")
        return self

    def _phase_durations(self) -> list[tuple[str, float, float]]:
        """(phase, its longest nominal duration in s, the time it may take)."""
        t, r = self.phase_timeout_s, self.retract_timeout_s
        return [("swing (pi rad at swing_speed_rad_s)", np.pi / self.swing_speed_rad_s, t),
                ("approach (max_approach_m at approach_speed_m_s)", self.max_approach_m / self.approach_speed_m_s, t),
                ("settle (settle_s)", self.settle_s, t),
                ("normal ramp (fz_max_n at normal_ramp_n_per_s)", self.fz_max_n / self.normal_ramp_n_per_s, t),
                ("tangential ramp (max_mu at tangential_ramp_per_s)", self.tangential_ramp_s, t),
                ("retract (retract_clearance_m at retract_speed_m_s)",
                 self.retract_clearance_m / self.retract_speed_m_s, r)]

    @property
    def nominal_probe_s(self) -> float:
        """Rig time of one probe that holds (the longest outcome without a timeout), for session estimates:
        a typical swing, the approach from the clearance, settle, both ramps and the retract."""
        swing = 1.0 / self.swing_speed_rad_s
        return swing + self.approach_clearance_m / self.approach_speed_m_s + sum(
            s for name, s, _ in self._phase_durations()[2:])

    @property
    def tangential_ramp_s(self) -> float:
        """The longest tangential ramp: up to max_mu, then HELD_S at it (a probe that holds ends there)."""
        return self.max_mu / self.tangential_ramp_per_s + HELD_S

    @property
    def loaded_n(self) -> float:
        """F_z above which |F_T|/F_z is read: :data:`LOADED_FRACTION` of F_zmax (a sliding foot's normal force
        collapses, and the ratio then means nothing)."""
        return LOADED_FRACTION * self.fz_max_n

    @property
    def retract_bound_n(self) -> float:
        return self.retract_force_limit_n if self.retract_force_limit_n is not None else 2 * self.fz_max_n



SPEED_SPAN_NS = 20_000_000  # slip speed: tracked displacement over the latest >= 20 ms
REFERENCE_NS = 25_000_000  # the slide's reference: the tracked point's mean over its phase's first 25 ms, or ...
REST_REFERENCE_NS = 50_000_000  # ... over the 50 ms before it, where the foot rested under load
NOISE_SIGMAS = 5.0  # half the slip distance is at least this many σ of the smoothed displacement's noise
MAX_SMOOTHING_NS = 100_000_000  # the trailing mean spans at most 100 ms of frames


def is_slip(distance: float | np.ndarray, speed: float | np.ndarray, p: ProbeProtocol) -> bool | np.ndarray:
    """The foot slid: further than the slip distance, or faster than the slip speed once half way there."""
    return (distance > p.slip_distance_m) | ((speed > p.slip_speed_m_s) & (distance > 0.5 * p.slip_distance_m))


def track_noise(xy: np.ndarray) -> float:
    """σ (m) of the noisier horizontal coordinate of a tracked point at rest (frames (n, >= 2) of the settle, the
    foot loaded on its foothold): the RMS of successive frames' differences over √2, leaving out those beyond 5
    MADs (a landing's few frames of bounce). The RMS, not the MAD alone: over a settle's 30 frames the MAD read
    a rigid body's noise 10-30% low, and the test then fired on it. NaN with fewer than 5 frames."""
    xy = np.asarray(xy, dtype=float)
    if len(xy) < 5:
        return float("nan")
    d = np.diff(xy[:, :2], axis=0)
    d = d - np.median(d, axis=0)
    spread = 1.4826 * np.median(np.abs(d), axis=0)
    keep = np.abs(d) <= 5 * np.maximum(spread, 1e-12)
    rms = np.sqrt(np.sum(np.where(keep, d**2, 0.0), axis=0) / np.maximum(keep.sum(axis=0), 1))
    return float(rms.max() / np.sqrt(2))


def smoothing_frames(t_ns: np.ndarray, xy: np.ndarray, p: ProbeProtocol, reference_ns: int = REFERENCE_NS) -> int:
    """Frames in the trailing mean the slip test reads a stream through, from its frames (t_ns, xy) in the settle
    (:func:`track_noise`): the fewest that keep half the slip distance NOISE_SIGMAS σ of the displacement's noise
    away (the mean of n frames against a reference of m, `reference_ns` of frames: σ² (1/n + 1/m); the normal
    ramp's reference spans REFERENCE_NS, the tangential ramp's REST_REFERENCE_NS). 1 for markers' centroids
    (σ ~0.1 mm); 2-20 for a rigid body's origin 5 cm below its markers, whose rotation noise the lever arm
    multiplies (σ 0.35-0.65 mm); at most MAX_SMOOTHING_NS of frames. A stream of unknown noise is read frame by
    frame."""
    noise, frame_ns = track_noise(xy), sample_period_s(t_ns, fallback_s=0.0) * 1e9
    if not np.isfinite(noise) or noise <= 0 or not frame_ns > 0:
        return 1
    cap = max(1, int(MAX_SMOOTHING_NS // frame_ns))
    m = max(1, round(reference_ns / frame_ns))
    budget = (0.5 * p.slip_distance_m / (NOISE_SIGMAS * noise)) ** 2 - 1 / m
    return cap if budget * cap <= 1 else max(1, min(cap, int(np.ceil(1 / budget - 1e-9))))


def slide_reference(t_ns: np.ndarray, xy: np.ndarray, start_ns: int, rested: bool = False) -> np.ndarray:
    """The slide's reference for each frame of a phase that began at `start_ns`, from frames (t_ns, xy) that
    may begin before it: (m, 2) for its m frames stamped at or after the start.

    After a phase where the foot rested under load (`rested`: the tangential ramp follows F_zmax held for
    0.1 s), the mean of the frames of the REST_REFERENCE_NS before the start. Otherwise (the normal ramp: a foot
    may still be sliding from its settle as it begins), for each frame the mean of the phase's frames before it
    that were stamped in its first REFERENCE_NS, the first frame itself for the first. Either way a start moved
    by a few ms moves the reference by a frame's share of a mean, not by a frame's noise, and the prober, which
    has only the frames before, computes the same."""
    t = np.asarray(t_ns)
    xy = np.asarray(xy, dtype=float)[:, :2]
    a = int(np.searchsorted(t, start_ns))
    phase = xy[a:]
    if rested:
        before = xy[int(np.searchsorted(t, start_ns - REST_REFERENCE_NS)):a]
        if len(before):
            return np.broadcast_to(before.mean(axis=0), phase.shape)
    if not len(phase):
        return phase
    window = max(1, int(np.searchsorted(t[a:], start_ns + REFERENCE_NS)))
    count = np.clip(np.arange(len(phase)), 1, window)
    return cast(np.ndarray, np.cumsum(phase, axis=0)[count - 1] / count[:, None])


def smoothed(xy: np.ndarray, n: int) -> np.ndarray:
    """The trailing mean of n frames (fewer at the start)."""
    xy = np.asarray(xy, dtype=float)[:, :2]
    if n <= 1:
        return xy
    c = np.cumsum(np.vstack([np.zeros((1, 2)), xy]), axis=0)
    k = np.arange(1, len(xy) + 1)
    lo = np.maximum(k - n, 0)
    return cast(np.ndarray, (c[k] - c[lo]) / (k - lo)[:, None])


def slide(t_ns: np.ndarray, xy: np.ndarray, reference: np.ndarray, n: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Per tracked frame of a phase: the distance of the trailing n-frame mean from the reference (one point, or
    one a frame), and its speed over the latest >= SPEED_SPAN_NS (0 before there is such a frame). A trailing
    mean spreads a step over its n frames, so the speed is the mean's displacement over SPEED_SPAN_NS plus that
    spread, per SPEED_SPAN_NS: a foot that slid 1.5 mm within 20 ms reads the same speed through any mean (a
    rigid body's 5-frame mean read 0.02 m/s of a 0.05 m/s slide, and a short slide was no slip)."""
    t = np.asarray(t_ns, dtype=np.int64)
    s = smoothed(xy, n)
    d = s - np.asarray(reference, dtype=float)[..., :2]
    spread = int((n - 1) * sample_period_s(t, fallback_s=0.0) * 1e9) if n > 1 else 0
    old = np.searchsorted(t, t - SPEED_SPAN_NS - spread, side="right") - 1  # newest frame at least that older
    j = np.maximum(old, 0)
    span = np.where(old >= 0, t - t[j] - spread, 1)  # no 0/0 where there is no older frame (no np.errstate: the
    speed = np.where(old >= 0, np.hypot(*(s - s[j]).T) / (span * 1e-9), 0.0)  # prober calls this at 200 Hz)
    return np.hypot(d[:, 0], d[:, 1]), speed


def _slide_newest(t_ns: np.ndarray, xy: np.ndarray, reference: np.ndarray, n: int) -> tuple[float, float]:
    """:func:`slide` of the newest frame alone, the same floating-point operations on the same values (so the same
    bits): the prober's slip test, which asks only that frame, in O(1) for markers (n = 1)."""
    t = np.asarray(t_ns, dtype=np.int64)
    xy = np.asarray(xy, dtype=float)[:, :2]
    i = len(t) - 1
    spread, cumulative = 0, None
    if n > 1:  # smoothed()'s cumulative sum over the phase's frames, as it has it
        spread = int((n - 1) * sample_period_s(t, fallback_s=0.0) * 1e9)
        cumulative = np.cumsum(np.vstack([np.zeros((1, 2)), xy]), axis=0)
    ref = np.asarray(reference, dtype=float)[..., :2]
    s = _mean_at(xy, cumulative, i, n)
    d = s - (ref[i] if ref.ndim == 2 else ref)
    old = int(np.searchsorted(t, t[i] - SPEED_SPAN_NS - spread, side="right")) - 1
    speed = 0.0
    if old >= 0:
        step = s - _mean_at(xy, cumulative, old, n)
        speed = float(np.hypot(step[0], step[1]) / (int(t[i] - t[old] - spread) * 1e-9))
    return float(np.hypot(d[0], d[1])), speed


def _mean_at(xy: np.ndarray, cumulative: np.ndarray | None, k: int, n: int) -> np.ndarray:
    """smoothed(xy, n)[k] from smoothed()'s own cumulative sum (None: n = 1, the frame itself)."""
    if cumulative is None:
        return cast(np.ndarray, xy[k])
    lo = max(k + 1 - n, 0)
    return cast(np.ndarray, (cumulative[k + 1] - cumulative[lo]) / np.float64(k + 1 - lo))


def find_slip(t_ns: np.ndarray, xy: np.ndarray, reference: np.ndarray, n: int, p: ProbeProtocol,
              last: bool = False) -> tuple[int, int, float] | None:
    """The first of a phase's tracked frames (t_ns, xy) where the foot has slid (:func:`is_slip` of
    :func:`slide`) against its reference (:func:`slide_reference`: one a frame, or one point for all), as
    (index, stamp, direction). The stamp is when the slide crossed the threshold, interpolated between that
    frame and the one before and taken back by half the trailing mean: a reference a little off moves it by a
    fraction of a frame, not by a frame (the onset's μ_F, read over the turns before it, steps by 0.05 a turn).
    The direction is the slide's from the reference. None if it did not slide. `last`: only the newest frame is
    asked, as the prober asks on each new frame (its frames may start later than the phase's, by more than the
    rule looks back: SLIDE_HISTORY_NS). The prober and the labeller: one rule."""
    if len(t_ns) < 1:
        return None
    if last:  # the newest frame's values alone: the prober asks at 200 Hz over a phase of up to 15 s of frames
        i = len(t_ns) - 1
        dist_i, speed_i = _slide_newest(t_ns, xy, reference, n)
        if not is_slip(dist_i, speed_i, p):
            return None
    else:
        dist, speed = slide(t_ns, xy, reference, n)
        hit = np.flatnonzero(is_slip(dist, speed, p))
        if not len(hit):
            return None
        i = int(hit[0])
        dist_i = dist[i]
    ref = np.asarray(reference, dtype=float)[..., :2]
    ref = ref[i] if ref.ndim == 2 else ref
    s = smoothed(np.asarray(xy)[max(0, i - n):i + 1], n)[-2:]  # frames i - 1 and i, as the trailing mean has them
    d = s[-1] - ref
    back = 0.0  # ns before frame i; the stamp stays an integer: a float of ns since the epoch steps by 256 ns
    if i > 0:
        threshold = p.slip_distance_m if dist_i > p.slip_distance_m else 0.5 * p.slip_distance_m
        before, frame = float(np.hypot(*(s[0] - ref))), float(t_ns[i] - t_ns[i - 1])
        crossing = (threshold - before) / (dist_i - before) if dist_i > before else 1.0
        back = frame * (1.0 - min(1.0, max(0.0, crossing)) + 0.5 * (n - 1))
    return i, int(t_ns[i]) - int(round(back)), float(np.arctan2(d[1], d[0]))


SLIDE_HISTORY_NS = 2 * MAX_SMOOTHING_NS + SPEED_SPAN_NS + 50_000_000  # what find_slip looks back at most


ONSET_PASS_SEEN = 0.2  # the latest pass of the force through the sector counts fully once this much of it is seen


def onset_mu(mu: np.ndarray, direction: np.ndarray, t_ns: np.ndarray, slip_direction: float, t_slip_ns: int,
             rotation_hz: float, sector: float = np.radians(30)) -> float:
    """μ_F at slip onset from the tangential ramp's |F_T|/F_z samples at times `t_ns` (NaN while unloaded) and
    the directions the foot pushed in: the peak of the 10 ms means (:func:`trailing_means`, each over the
    samples as recorded) that end within the last turn of the force before the tracker frame that showed the
    slip (`t_slip_ns`, its exposure time), leaving out the final 30 ms, when the foot was already sliding, and
    counting only the means whose middle sample's force pointed within ±30° of the direction the foot then
    slid. On a slope the limit depends on the direction: uphill the foot holds more than downhill, where it
    finally breaks. The sector is that wide because the force keeps turning (1.8°/ms at 5 Hz) while the foot
    gathers the slide the tracker sees, so the slide's direction lags the force's at onset by 10-30°: with
    ±12° a third of the flat-ground probes at μ 0.3 missed the onset's own samples and read the turn before it,
    0.025 low. The means are taken first and chosen after: a sample on the sector's or the window's edge then
    adds or drops one mean, close to its neighbours, where choosing samples first made a mean of the few inside
    jump (5 of 100 blocks labels moved by 0.01-0.05 when the reference moved 2 ms). The latest pass of the force
    through the sector, where the window's end cut it, counts by how much of it was seen before that end, fully
    from ONSET_PASS_SEEN of it: between the pass before, which held, and the few samples of this one a label would
    otherwise step by a turn's growth of the ramp (0.05) as its slip's stamp moved by a ms. 0.2 of a pass (6.7 ms
    at 5 Hz) is the shortest blend that keeps a 1 ms move of the stamp under 0.01 of μ_F, so the least change to
    the labels that removes the step. The probe and the offline labels both use this."""
    t_ns = np.asarray(t_ns)
    win = peak_window(sample_period_s(t_ns))
    means = trailing_means(mu, win)
    end = t_slip_ns - 30_000_000
    before_end = t_ns - end  # ns, small integers: compared as floats, stamps since the epoch would round to 256 ns
    keep = (before_end <= 0) & (before_end > -1e9 / max(rotation_hz, 1e-3)) & np.isfinite(means)
    middle = np.clip(np.arange(len(t_ns)) - win // 2, 0, max(0, len(t_ns) - 1))
    off = np.angle(np.exp(1j * (np.asarray(direction, dtype=float)[middle] - slip_direction)))
    aimed = np.flatnonzero(keep & (np.abs(off) <= sector))
    if not len(aimed):  # no push within the sector (the foot slid off sideways, e.g. over a crest): the turn's peak
        return float(np.max(means[keep])) if keep.any() else float("nan")
    pass_ns = sector / (np.pi * max(rotation_hz, 1e-3)) * 1e9  # the force's time within the sector, each turn
    gaps = np.flatnonzero(np.diff(t_ns[aimed]) > 0.5 * pass_ns)
    now, before = (aimed[gaps[-1] + 1:], aimed[:gaps[-1] + 1]) if len(gaps) else (aimed, aimed[:0])
    latest = float(np.max(means[now]))
    if not len(before):
        return latest
    held = float(np.max(means[before]))
    seen = min(1.0, (end - int(t_ns[now[0]])) / (ONSET_PASS_SEEN * pass_ns))
    return held + seen * max(0.0, latest - held)


def trailing_means(mu: np.ndarray, win: int) -> np.ndarray:
    """The mean of each sample's `win` samples up to it (NaN samples left out; NaN for a mean with less than half
    its window, and for the first win - 1)."""
    mu = np.asarray(mu, dtype=float)
    valid = np.isfinite(mu)
    num = np.convolve(np.where(valid, mu, 0.0), np.ones(win))[: len(mu)]
    cnt = np.convolve(valid.astype(float), np.ones(win))[: len(mu)]
    means = np.where(cnt >= 0.5 * win, num / np.maximum(cnt, 1), np.nan)
    means[: win - 1] = np.nan
    return means


def lift_direction(contact: np.ndarray, threshold: float, min_up: float = 0.5) -> np.ndarray:
    """Unit direction to lift a foot off its foothold: the contact normal, i.e. the direction of the ground's
    force on the foot (in a groove, the sum of both flanks' pushes). Tilted no further than 60 deg from
    vertical, and straight up when there is no contact to tell."""
    norm = float(np.linalg.norm(contact))
    if norm < threshold:
        return np.array([0.0, 0.0, 1.0])
    n = contact / norm
    if n[2] < min_up:
        horizontal = float(np.hypot(n[0], n[1]))
        scale = np.sqrt(1 - min_up**2) / horizontal if horizontal > 0 else 0.0
        n = np.array([n[0] * scale, n[1] * scale, min_up])
    return cast(np.ndarray, n / np.linalg.norm(n))


def peak_mu(mu: np.ndarray, win: int) -> float:
    """The peak of the `win`-sample means of |F_T|/F_z (NaN samples left out; a mean needs half its window)."""
    means = trailing_means(mu, win)
    return float(np.nanmax(means)) if np.isfinite(means).any() else float("nan")


def force_ratio(force: np.ndarray, fz_min: float) -> np.ndarray:
    """|F_T| / F_z of contact forces (..., 3); NaN where F_z <= fz_min (a sliding foot's normal force collapses
    and the ratio means nothing)."""
    f = np.asarray(force, dtype=float)
    if f.shape == (3,) and fz_min >= 0:  # the control loop's one force a tick: np.errstate alone costs it ~5 us
        fx, fy, fz = f.tolist()
        return np.asarray(float(np.hypot(fx, fy)) / fz if fz > fz_min else np.nan)  # fz > 0: no 0/0
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(f[..., 2] > fz_min, np.hypot(f[..., 0], f[..., 1]) / f[..., 2], np.nan)


def push_direction(force: np.ndarray) -> np.ndarray:
    """Direction (rad) of the tangential force the foot applies: opposite to the ground's reaction."""
    f = np.asarray(force, dtype=float)
    return cast(np.ndarray, np.arctan2(-f[..., 1], -f[..., 0]))


class Outcome(StrEnum):
    """How a probe ended. Equal to its name as a string, the form the labels and reports carry."""

    SLIPPED = "slipped"  # the foot slipped in the tangential ramp: μ_F is the ratio at the slip
    HELD = "held"  # the ramp reached max_mu without a slip: μ_F is max_mu (a lower bound)
    SLIPPED_NORMAL = "slipped_normal"  # the foot slid in the normal ramp already: μ_F = 0
    ABORTED = "aborted"  # the rig stopped the probe before it measured (a fault, a bound, no contact)


# Which outcomes each statistic counts. Every label, prediction and exploration uses LABELLED: a foothold that
# slides under the normal load alone is as unrobust as it gets (μ_F = 0). The sessions' and the incline's μ_F
# statistics use RAMP_MEASURED: they describe what the tangential ramp read, which a slipped_normal never ran.
LABELLED = (Outcome.SLIPPED, Outcome.HELD, Outcome.SLIPPED_NORMAL)
RAMP_MEASURED = (Outcome.SLIPPED, Outcome.HELD)


# -- the planar contact model --------------------------------------------------------------------------------
def planar_mu_f_at_angle(friction_angle: np.ndarray | float, alpha: np.ndarray | float) -> np.ndarray:
    """:func:`planar_mu_f` of the friction angle atan μ (the friction fits search on a grid of it)."""
    return cast(np.ndarray, np.maximum(0.0, np.tan(np.asarray(friction_angle) - alpha)))


def planar_mu_f(friction: np.ndarray | float, alpha: np.ndarray | float) -> np.ndarray:
    """μ_F of a ball on a plane tilted by α, pushed horizontally downhill: tan(atan μ - α), 0 when the
    slope alone exceeds the friction cone (the foot slides in the normal ramp). The incline experiment's
    expectation and the ``physics`` predictor's model."""
    return planar_mu_f_at_angle(np.arctan(friction), alpha)

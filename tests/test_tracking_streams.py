"""Labels from whatever tracks the foot: markers, a rigid-body pose, or nothing (the forces); a slip onset that
does not move with the instant the tangential ramp is said to begin; event-free labelling that never invents
a result. On a real virtual-rig session, its logs cut down with mcap's own reader and writer."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
from scipy.spatial.transform import Rotation

from analysis.detect import find_probes, normal_ramp
from analysis.labels import (
    ProbeLabel,
    _label,
    _streams,
    compare_found,
    label_log,
    log_protocol,
    probe_events,
    steadiest_point,
)
from contract.leg import foot_pose_from_markers
from contract.probemaths import (
    REST_REFERENCE_NS,
    ProbeProtocol,
    find_slip,
    onset_mu,
    sample_period_s,
    slide_reference,
    smoothing_frames,
    track_noise,
)
from logformat.messages.probe_pb2 import ProbeEvent, ProbePhase
from logformat.reader import Log
from rig.config import RigConfig, SimConfig
from rig.experiment import parse_footholds, probe_session

P = ProbeProtocol()
LABELLED = ("slipped", "held", "slipped_normal")


def copy_log(src: Path, dst: Path, keep: Callable[[str, int], bool]) -> None:
    """The log with only the messages `keep(topic, log_time)` says, records copied as they are; a topic none of
    whose messages is kept is not in it."""
    with open(src, "rb") as f, open(dst, "wb") as g:
        reader, writer = make_reader(f), Writer(g, compression=CompressionType.ZSTD)
        writer.start("footprobe", "test")
        summary = reader.get_summary()
        assert summary is not None
        schemas = {sid: writer.register_schema(s.name, s.encoding, s.data) for sid, s in summary.schemas.items()}
        channels: dict[int, int] = {}
        for m in reader.iter_metadata():
            writer.add_metadata(m.name, m.metadata)
        for _, channel, msg in reader.iter_messages():
            if keep(channel.topic, msg.log_time):
                if channel.id not in channels:
                    channels[channel.id] = writer.register_channel(channel.topic, channel.message_encoding,
                                                                   schemas[channel.schema_id], channel.metadata)
                writer.add_message(channels[channel.id], msg.log_time, msg.data, msg.publish_time, msg.sequence)
        writer.finish()


def without(*topics: str) -> Callable[[str, int], bool]:
    return lambda topic, _t: topic not in topics


@pytest.fixture(scope="module")
def blocks(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("tracking") / "blocks.mcap"
    probe_session(RigConfig(sim=SimConfig(terrain="blocks")), parse_footholds("grid:3x3"), path, scan_frames=0,
                  progress=False)
    return path


@pytest.fixture(scope="module")
def event_labels(blocks: Path) -> list[ProbeLabel]:
    """The session's labels from its events (3x3 on blocks without a scan: the first probe lands on an edge and
    is aborted at the force limit, the others are measured)."""
    labels, summary = label_log(blocks)
    assert summary["agree"] == summary["probes"] == 9  # the prober and the labeller share the slip rule
    assert sum(lb.outcome in LABELLED for lb in labels) >= 7
    return labels


def _matched(labels: list[ProbeLabel], found: list[ProbeLabel], within: float) -> dict:
    check = compare_found(labels, found, within)
    assert check["found"] == check["event_probes"] == sum(lb.outcome in LABELLED for lb in labels)
    assert check["extra"] <= 9 - check["event_probes"]  # an aborted probe may be found, labelled from its streams
    return check


def test_markers_alone_give_the_events_labels(blocks: Path, event_labels: list[ProbeLabel], tmp_path: Path) -> None:
    copy_log(blocks, tmp_path / "s.mcap", without("/probe/events"))
    found, summary = label_log(tmp_path / "s.mcap")
    assert summary["source"] == "streams"
    check = _matched(event_labels, found, 0.01)
    assert check["same_outcome"] == check["within_count"] == check["labelled_pairs"] == check["event_probes"]


def test_a_rigid_body_pose_alone_gives_the_events_labels(blocks: Path, event_labels: list[ProbeLabel],
                                                          tmp_path: Path) -> None:
    """What Vicon and OptiTrack publish: the foot centre's pose, whose position is 3-5x noisier than the markers'
    centroid (their rotation noise times the 5 cm lever to the ball). The labeller tracks the body's steadiest
    point instead, from the pose's orientation, and so reads the markers' labels. Before the slip test read each
    stream's own noise, 7 of 9 probes here read slipped_normal, μ_F 0."""
    copy_log(blocks, tmp_path / "p.mcap", without("/probe/events", "/tracker/markers"))
    with Log.open(tmp_path / "p.mcap") as log:
        assert "/foot/pose" in log.topics and "/tracker/markers" not in log.topics
    found, _ = label_log(tmp_path / "p.mcap")
    check = _matched(event_labels, found, 0.01)
    assert check["same_outcome"] == check["within_count"] == check["labelled_pairs"] == check["event_probes"]


def test_a_pose_without_its_orientation_still_gives_the_events_outcomes(blocks: Path, event_labels: list[ProbeLabel],
                                                                         tmp_path: Path) -> None:
    """A rigid body's position alone (its orientation constant, as footprobe logged it before 2026-12-22): the
    slip test reads it through the trailing mean its noise asks for."""
    copy_log(blocks, tmp_path / "p.mcap", without("/probe/events", "/tracker/markers"))
    with Log.open(tmp_path / "p.mcap") as log:
        s = _streams(log)
    with Log.open(blocks) as log:
        pose = log.series("/foot/pose", tuple(f"pose.position.{a}" for a in "xyz"))
    position = np.stack([pose[f"pose.position.{a}"] for a in "xyz"], axis=-1)
    assert not np.allclose(s.centroid, position)  # the steadiest point, not the origin
    still = np.ones(len(position), dtype=bool)
    np.testing.assert_array_equal(steadiest_point(position, np.tile([0.0, 0.0, 0.0, 1.0], (len(position), 1)),
                                                  still), position)
    s.centroid = position
    found = [_label(pid, evs, s, P, 0.03, found=True)
             for pid, evs in find_probes(s.ft_t, s.force, s.foot, P, s.control_period_ns).items()]
    check = _matched(event_labels, found, 0.03)
    n = check["event_probes"]
    assert check["same_outcome"] >= n - 1 and check["within_count"] >= n - 2


def test_the_steadiest_point_of_a_rigid_body_is_its_markers_centroid() -> None:
    """Three markers 18 mm about their centroid, 0.2 mm noise each, the body's origin 5 cm below them at the
    ball: the origin's track is 3-5x noisier than the centroid's, and the point found from the frames at rest
    is the centroid, as steady."""
    rng = np.random.default_rng(4)
    model = np.array([[0.018 * np.cos(a), 0.018 * np.sin(a), 0.05] for a in 2 * np.pi * np.arange(3) / 3])
    n = 600
    truth = np.column_stack([np.linspace(0, 0.01, n), np.zeros(n), np.full(n, 0.02)])  # a slow drift
    origin, quat, centroid = np.empty((n, 3)), np.empty((n, 4)), np.empty((n, 3))
    for k in range(n):
        observed = truth[k] + model + rng.normal(0.0, 2e-4, model.shape)
        pose = foot_pose_from_markers(observed, np.ones(3, dtype=bool), model)
        assert pose is not None
        origin[k], R = pose
        quat[k] = Rotation.from_matrix(R).as_quat()
        centroid[k] = observed.mean(axis=0)
    moved = steadiest_point(origin, quat, np.ones(n, dtype=bool))

    def noise(x: np.ndarray) -> float:
        return float(np.sqrt(np.mean(np.sum(np.diff(x, axis=0) ** 2, axis=-1))))
    assert noise(origin) > 3 * noise(centroid)
    assert noise(moved) < 1.1 * noise(centroid)
    offset = np.linalg.norm(moved - centroid, axis=-1)
    assert offset.max() < 3e-3 < 4.5e-2 < np.linalg.norm(origin - centroid, axis=-1).min()  # at the markers


def test_forces_alone_give_the_events_outcomes(blocks: Path, event_labels: list[ProbeLabel], tmp_path: Path) -> None:
    copy_log(blocks, tmp_path / "f.mcap", without("/probe/events", "/tracker/markers", "/foot/pose"))
    found, _ = label_log(tmp_path / "f.mcap")
    check = _matched(event_labels, found, 0.05)
    n = check["event_probes"]
    assert check["same_outcome"] >= n - 1 and check["within_count"] >= n - 2


@pytest.mark.parametrize("shift_ms", [-5, -2, 2, 5])
def test_the_onset_does_not_move_with_the_tangential_start(blocks: Path, shift_ms: int) -> None:
    """The tangential ramp's reference is the mean of the 50 ms of rest before it, and the slip's stamp is
    interpolated between frames: moving the start by a few ms moves neither by more than a frame's share.
    Before, -2 ms moved a quarter of the demo's labels by more than 0.01 (the reference was one frame)."""
    with Log.open(blocks) as log:
        p, probes, s = log_protocol(log), probe_events(log), _streams(log)
    moved = 0
    for pid, evs in probes.items():
        base = _label(pid, evs, s, p, 0.03)
        if base.outcome not in LABELLED:
            continue
        shifted = [(t + shift_ms * 1_000_000 if ev.kind == ProbeEvent.PHASE and ev.phase == ProbePhase.TANGENTIAL_RAMP
                    else t, ev) for t, ev in evs]
        lb = _label(pid, shifted, s, p, 0.03)
        moved += lb.outcome != base.outcome or not abs(lb.mu_f - base.mu_f) <= 0.01
    assert moved <= 1


def test_a_log_cut_inside_a_probe_leaves_that_probe_incomplete(blocks: Path, event_labels: list[ProbeLabel],
                                                               tmp_path: Path) -> None:
    """Cut during a probe's tangential ramp, without events: that probe is `incomplete`, not `held` at the μ_F it
    had reached; the probes before it keep their labels."""
    cut_probe = [lb for lb in event_labels if lb.outcome == "slipped"][2]
    cut = cut_probe.t_tangential_ns + 300_000_000
    assert cut < cut_probe.t_slip_ns
    copy_log(blocks, tmp_path / "cut.mcap", lambda topic, t: topic != "/probe/events" and t < cut)
    found, _ = label_log(tmp_path / "cut.mcap")
    assert found[-1].outcome == "incomplete" and "ends inside" in found[-1].note
    assert found[-1].t_start_ns >= cut_probe.t_start_ns
    before = [lb for lb in event_labels if lb.t_end_ns <= cut_probe.t_start_ns]
    check = compare_found(before, found[:-1], 0.01)
    assert check["found"] == check["same_outcome"] == check["within_count"] == check["event_probes"] >= 2


def test_stamps_repeated_in_pairs_give_the_same_probes(blocks: Path) -> None:
    """Some drivers stamp a burst of records alike: here every stamp repeated three times. The period comes
    from a robust estimate (it was the median difference, 0 here: ZeroDivisionError in the probe search)."""
    with Log.open(blocks) as log:
        p, s = log_protocol(log), _streams(log)
    paired = s.ft_t[np.arange(len(s.ft_t)) // 3 * 3]
    assert float(np.median(np.diff(paired))) == 0.0
    assert sample_period_s(paired) == pytest.approx(sample_period_s(s.ft_t), rel=1e-3)
    base = find_probes(s.ft_t, s.force, s.foot, p, s.control_period_ns)
    again = find_probes(paired, s.force, s.foot, p, s.control_period_ns)
    assert len(again) == len(base) == 9
    for a, b in zip(base.values(), again.values(), strict=True):
        assert [ev.kind for _, ev in a] == [ev.kind for _, ev in b]
        assert max(abs(ta - tb) for (ta, _), (tb, _) in zip(a, b, strict=True)) <= 2_000_000


def test_the_tangential_start_is_a_control_tick_after_the_ramp_not_an_ft_sample(blocks: Path) -> None:
    """A Net F/T streams at up to 7 kHz: the tick comes from the log's drives (1 kHz here), not from the F/T."""
    with Log.open(blocks) as log:
        s = _streams(log)
    assert s.control_period_ns == pytest.approx(1_000_000, rel=0.01)


def test_sample_period_is_robust_and_never_zero() -> None:
    t = np.arange(0, 1_000_000_000, 1_000_000)
    assert sample_period_s(t) == pytest.approx(1e-3)
    assert sample_period_s(np.delete(t, np.arange(5, 1000, 50))) == pytest.approx(1e-3, rel=0.02)  # 2% lost
    assert sample_period_s(t[np.arange(1000) // 2 * 2]) == pytest.approx(1e-3)  # stamps in pairs
    assert sample_period_s(np.zeros(10, dtype=np.int64)) == 1e-3  # stamps that never advance: the fallback
    assert sample_period_s(np.array([5])) == 1e-3


def _track(n: int, sigma: float, seed: int, slide_from: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """A tracked point at 200 Hz with white noise `sigma` per axis; from frame `slide_from` on it slides
    along +y at 5 cm/s."""
    rng = np.random.default_rng(seed)
    t = np.arange(n, dtype=np.int64) * 5_000_000
    xy = rng.normal(0.0, sigma, (n, 2))
    if slide_from is not None:
        xy[slide_from:, 1] += 0.05 * (t[slide_from:] - t[slide_from]) * 1e-9
    return t, xy


@pytest.mark.parametrize("sigma", [1.15e-4, 4.5e-4, 6e-4])
def test_a_stream_at_rest_never_slips_whatever_its_noise(sigma: float) -> None:
    """Markers' centroid (0.115 mm), a rigid body's origin 5 cm below its markers (0.45 mm), and worse:
    the noise read in the settle sets the trailing mean, and a foot at rest for 4 s never slips."""
    settle_t, settle = _track(30, sigma, 0)
    assert track_noise(settle) == pytest.approx(sigma, rel=0.35)
    n = smoothing_frames(settle_t, settle, P)
    assert (n == 1) == (sigma < 2e-4)
    for seed in range(1, 6):
        t, xy = _track(800, sigma, seed)
        assert find_slip(t, xy, slide_reference(t, xy, 0), n, P) is None


@pytest.mark.parametrize("sigma", [1.15e-4, 4.5e-4])
def test_a_slide_is_found_where_and_the_way_it_went(sigma: float) -> None:
    settle_t, settle = _track(30, sigma, 0)
    n = smoothing_frames(settle_t, settle, P)
    t, xy = _track(400, sigma, 7, slide_from=200)
    found = find_slip(t, xy, slide_reference(t, xy, 0), n, P)
    assert found is not None
    _, stamp, direction = found
    print(f"sigma {sigma * 1e3:.3f} mm: n {n}, stamp {(stamp - t[200]) * 1e-6:.1f} ms after the slide began")
    assert 0.02 < (stamp - t[200]) * 1e-9 < 0.045  # 1.5 mm at 5 cm/s (30 ms), the speed already past 30 mm/s
    assert abs(np.angle(np.exp(1j * (direction - np.pi / 2)))) < np.radians(20)


def test_the_reference_is_causal_and_the_prober_reads_the_same() -> None:
    """In the normal ramp frame k's reference is the mean of the phase's frames before it within its first
    25 ms; in the tangential ramp, the frames of the 50 ms of rest before it: what the prober has."""
    t, xy = _track(40, 1e-4, 3)
    start = int(t[20])
    ref = slide_reference(t, xy, start)
    assert ref.shape == (20, 2)
    np.testing.assert_allclose(ref[0], xy[20])
    np.testing.assert_allclose(ref[3], xy[20:23].mean(axis=0))
    np.testing.assert_allclose(ref[-1], xy[20:25].mean(axis=0))  # frames at 0, 5, ..., 20 ms of the phase
    rested = slide_reference(t, xy, start, rested=True)
    np.testing.assert_allclose(rested, np.broadcast_to(xy[10:20].mean(axis=0), (20, 2)))


def test_a_short_fast_slide_is_a_slip_through_any_trailing_mean() -> None:
    """A prober that stopped the foot 1.6 mm into a 5 cm/s slide (the markers saw it): a rigid body's origin,
    noise 0.55 mm, read through the trailing mean its noise asks for, sees the same slip. The mean spreads the
    slide over its frames, so the speed is read over that spread too (before: 0.02 m/s, and no slip)."""
    sigma = 5.5e-4
    settle_t, settle = _track(30, sigma, 0)
    n = smoothing_frames(settle_t, settle, P, REST_REFERENCE_NS)
    assert n > 2
    t, xy = _track(300, sigma, 11)
    start, slide_from = int(t[100]), 180
    xy[slide_from:, 1] += np.minimum(0.05 * (t[slide_from:] - t[slide_from]) * 1e-9, 0.0016)
    phase = t >= start
    found = find_slip(t[phase], xy[phase], slide_reference(t, xy, start, rested=True), n, P)
    assert found is not None
    assert abs(found[1] - t[slide_from]) < 40_000_000
    assert abs(np.angle(np.exp(1j * (found[2] - np.pi / 2)))) < np.radians(30)


def _turning_ramp(weak: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """|F_T|/F_z at 1 kHz growing 0.25/s while the push turns at 5 Hz, 0.1 higher when aimed away from `weak`
    (a slope: the foot holds more uphill), with 0.003 of noise."""
    t = np.arange(4000, dtype=np.int64) * 1_000_000
    direction = 2 * np.pi * 5.0 * t * 1e-9
    mu = 0.25 * t * 1e-9 + 0.05 * (1 - np.cos(direction - weak)) + np.random.default_rng(2).normal(0, 3e-3, len(t))
    return mu, np.angle(np.exp(1j * direction)), t


def test_the_onset_does_not_step_as_the_slip_stamp_moves() -> None:
    """The slip's stamp swept over two turns in 0.25 ms steps: μ_F moves by far less than 0.01 a step, where the
    window's end cutting the latest pass through the sector stepped it by a turn's growth (0.05)."""
    mu, direction, t = _turning_ramp(weak=1.0)
    stamps = np.arange(2_000_000_000, 2_400_000_000, 250_000)
    values = np.array([onset_mu(mu, direction, t, 1.0, int(s), 5.0) for s in stamps])
    assert np.all(np.isfinite(values))
    assert np.max(np.abs(np.diff(values))) < 0.006
    # the value is the ramp in the weak direction at the last pass before the onset window ends: within a turn
    ramp = 0.25 * (stamps - 30_000_000) * 1e-9
    assert np.all(values <= ramp + 0.02) and np.all(values >= ramp - 0.06)


def test_a_landing_that_bounces_on_an_edge_keeps_its_normal_ramp() -> None:
    """A foot landing on a block's edge bounces: F_z spikes to 28 N within a 0-12 N settle. The ramp's top is
    where F_z reaches F_zmax and holds it, not the spike (4 of 36 blocks probes lost their tangential ramp)."""
    t = np.arange(1500, dtype=np.int64) * 1_000_000
    fz = np.zeros(len(t))
    fz[5:8], fz[40:45], fz[160:170] = 28.0, 10.0, 24.0  # bounces, the last within the normal ramp's start
    ramp_start = 200
    since = (t[ramp_start:] - t[ramp_start]) * 1e-9
    fz[ramp_start:] = np.minimum(P.fz_max_n, P.contact_threshold_n + P.normal_ramp_n_per_s * since)
    fz[ramp_start - 50:ramp_start] = np.maximum(fz[ramp_start - 50:ramp_start], P.contact_threshold_n)
    found = normal_ramp(t, fz, 0, len(t) - 1, P)
    assert found is not None
    start, end = found
    assert abs(start - t[ramp_start]) < 3_000_000
    assert abs(end - (t[ramp_start] + (P.fz_max_n - P.contact_threshold_n) / P.normal_ramp_n_per_s * 1e9)) < 3_000_000


def test_without_tracking_a_hop_the_foot_recovers_from_is_not_its_slip() -> None:
    """From the forces alone, the foot giving way (F_z off its plateau for 20 ms) and then bearing the turning
    ramp again hopped: the slip is where it gave way for good (on natural a 1 mm hop, which the tracker saw within
    its 3 mm, had been read as the slip a turn early and 0.04-0.05 low). A probe whose only hop it recovered
    from did not slip."""
    from analysis.labels import _force_slip, _Streams

    p = ProbeProtocol()
    t = np.arange(0, 3_000_000_000, 1_000_000, dtype=np.int64)  # a 1 kHz F/T over a 3 s tangential ramp
    ratio = p.tangential_ramp_per_s * t * 1e-9
    angle = 2 * np.pi * p.rotation_hz * t * 1e-9
    fz = np.full(len(t), p.fz_max_n)

    def streams(fz: np.ndarray, ratio: np.ndarray) -> _Streams:
        force = np.column_stack([fz * ratio * np.cos(angle), fz * ratio * np.sin(angle), fz])
        return _Streams(t, force, np.empty(0, np.int64), np.empty((0, 3)), np.zeros((len(t), 3)), tracked=False)

    hop = (t >= 800_000_000) & (t < 820_000_000)
    fz_hop = np.where(hop, np.where(t < 810_000_000, 36.0, 3.0), fz)
    gone = t >= 1_500_000_000  # gave way for good: the prober stopped the ramp and lifted the foot
    slipped = _force_slip(streams(np.where(gone, 0.5, fz_hop), ratio), 0, int(t[-1]), p, tangential=True)
    assert slipped is not None and slipped[0] == 1_500_000_000
    assert _force_slip(streams(fz_hop, ratio), 0, int(t[-1]), p, tangential=True) is None  # it bore the rest
    ended = _force_slip(streams(fz_hop, ratio), 0, 840_000_000, p, tangential=True)  # less than a quarter turn after
    assert ended is not None and ended[0] == 800_000_000


def test_without_tracking_a_foot_that_slid_off_as_the_normal_ramp_began_slipped_normal() -> None:
    """From the forces alone, a foot that slid off an edge as the normal ramp began bears ~1 N (a scrape's spikes
    of a few N) until it is lifted: a slip under the normal load, though the ramp's first 40 ms ask too little for
    its margin to see it. A foot that bounced off at the ramp's start and then bore the ramp did not slip."""
    from analysis.labels import _force_slip, _Streams

    p = ProbeProtocol()
    t = np.arange(0, 200_000_000, 1_000_000, dtype=np.int64)  # 1 kHz over the normal ramp's first 0.2 s

    def normal(fz: np.ndarray) -> tuple[int, float] | None:
        force = np.column_stack([np.zeros(len(t)), np.zeros(len(t)), fz])
        s = _Streams(t, force, np.empty(0, np.int64), np.empty((0, 3)), np.zeros((len(t), 3)), tracked=False)
        return _force_slip(s, 0, int(t[-1]), p, tangential=False)

    ramp = p.contact_threshold_n + p.normal_ramp_n_per_s * t * 1e-9
    slid = np.where(t < 8_000_000, ramp, 0.5)
    slid[[60, 90, 120]] = (3.0, 2.0, 2.0)  # the ball scraping the edge's flank
    found = normal(slid)
    assert found is not None and found[0] <= 12_000_000
    bounced = ramp.copy()
    bounced[:20] = 0.3  # in the air for 20 ms, then landed: the ramp goes on
    assert normal(bounced) is None
    assert normal(ramp) is None


def test_without_tracking_the_joints_date_and_aim_the_slip_the_forces_found() -> None:
    """Where the forces say the foot gave way, the joints' foot read by the tracker's rule gives the slip's stamp
    and direction: the forces' run begins after the slide crossed the slip distance, and their push turns with
    the ramp while a foot sliding off an edge goes where the edge sends it. The joints are read only around the
    forces' slip: a backlash jump after it (1.4 mm in 4 ms) is not read, and joints that show no slide leave the
    forces' own stamp."""
    from analysis.labels import _force_slip, _Streams

    p = ProbeProtocol()
    t = np.arange(-100_000_000, 2_000_000_000, 1_000_000, dtype=np.int64)  # the rest before, then the ramp
    tt = np.maximum(t, 0) * 1e-9
    ratio = p.tangential_ramp_per_s * tt
    angle = 2 * np.pi * p.rotation_hz * tt
    slide_at, heading, speed = 1_200_000_000, 1.0, 0.08  # m/s: sliding off an edge
    gave_way = slide_at + 20_000_000  # the forces give way 20 ms into the slide
    fz = np.where(t >= gave_way, 0.5, p.fz_max_n)
    force = np.column_stack([fz * ratio * np.cos(angle), fz * ratio * np.sin(angle), fz])
    foot = np.zeros((len(t), 3))
    moved = speed * np.clip(t - slide_at, 0, None) * 1e-9
    foot[:, 0], foot[:, 1] = moved * np.cos(heading), moved * np.sin(heading)
    jump = t >= slide_at + 60_000_000
    foot[jump, 0] += 1.4e-3  # the backlash's jump as the retract unloads the leg
    s = _Streams(t, force, np.empty(0, np.int64), np.empty((0, 3)), foot, tracked=False)
    stamp, direction = _force_slip(s, 0, int(t[-1]), p, tangential=True)
    crossing = slide_at + 0.5 * p.slip_distance_m / speed * 1e9  # half the distance, faster than the slip speed
    assert abs(stamp - crossing) <= 1_000_000
    assert abs(direction - heading) < 1e-6
    pushed = float(np.arctan2(-force[t == gave_way - 1_000_000, 1], -force[t == gave_way - 1_000_000, 0])[0])
    assert abs(np.angle(np.exp(1j * (pushed - heading)))) > 1.0  # the push pointed elsewhere
    s.foot[:] = 0.0  # joints that show no slide: the forces' own stamp stands
    assert _force_slip(s, 0, int(t[-1]), p, tangential=True)[0] == gave_way


def test_the_encoders_backlash_is_fitted_from_the_log_and_taken_out() -> None:
    """The encoders read each joint plus half its backlash on the side its torque pushes: a foot held on the
    plateau steps by J b where a torque changes sign. The fit finds b from those steps alone, leaves a joint that
    never flips at 0, and taking it out leaves the held foot still; a slip's steps do not move it."""
    from analysis.labels import encoder_backlash
    from contract.leg import HOME, foot_position

    p = ProbeProtocol()
    rng = np.random.default_rng(3)
    n = 4000
    q = np.tile(np.asarray(HOME, dtype=float), (n, 1)) + rng.normal(0.0, 1e-6, (n, 3))
    t = np.arange(n) * 1e-3
    signs = np.column_stack([np.sign(np.sin(2 * np.pi * 5 * t + 0.3)), np.sign(np.cos(2 * np.pi * 5 * t)),
                             np.ones(n)])  # the rotating load flips the first two; the knee always pushes one way
    truth = np.array([0.004, 0.003, 0.005])
    encoders = q + 0.5 * truth * signs
    encoders[3000:3020] += np.linspace(0, 0.01, 20)[:, None]  # a slip on the plateau: steps no backlash makes
    encoders[3020:] += 0.01
    fz = np.full(n, p.fz_max_n)
    b = encoder_backlash(encoders, signs, fz, p)
    assert np.allclose(b[:2], truth[:2], rtol=0.02) and b[2] == 0.0
    held = foot_position(encoders[:3000] - 0.5 * b * signs[:3000])
    assert np.ptp(held[:, :2], axis=0).max() < 0.05e-3 < np.ptp(foot_position(encoders[:3000])[:, :2], axis=0).max()
    assert np.array_equal(encoder_backlash(encoders, signs, np.zeros(n), p), np.zeros(3))  # never on the plateau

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

from analysis.detect import find_probes
from analysis.labels import ProbeLabel, _label, _streams, compare_found, label_log, log_protocol, probe_events
from analysis.log import Log
from contract.logformat.messages.probe_pb2 import ProbeEvent, ProbePhase
from contract.probemaths import (
    ProbeProtocol,
    find_slip,
    sample_period_s,
    slide_reference,
    smoothing_frames,
    track_noise,
)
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


def test_a_rigid_body_pose_alone_gives_the_events_outcomes(blocks: Path, event_labels: list[ProbeLabel],
                                                            tmp_path: Path) -> None:
    """What Vicon and OptiTrack publish: the foot centre's pose, whose noise is 3-4x the markers' centroid's
    (their rotation noise times the 5 cm lever to the ball). Before the slip test read each stream's own noise,
    7 of 9 probes here read slipped_normal, μ_F 0."""
    copy_log(blocks, tmp_path / "p.mcap", without("/probe/events", "/tracker/markers"))
    with Log.open(tmp_path / "p.mcap") as log:
        assert "/foot/pose" in log.topics and "/tracker/markers" not in log.topics
    found, _ = label_log(tmp_path / "p.mcap")
    check = _matched(event_labels, found, 0.03)
    n = check["event_probes"]
    assert check["same_outcome"] >= n - 1 and check["within_count"] >= n - 2
    assert sum(lb.outcome == "slipped_normal" for lb in found) <= sum(lb.outcome == "slipped_normal"
                                                                      for lb in event_labels) + 1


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

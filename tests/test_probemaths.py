"""The probe's maths on constructed inputs, and the foot controller's law, each against what it must give."""

from __future__ import annotations

import numpy as np
import pytest

from contract.probemaths import (
    SPEED_SPAN_NS,
    ProbeProtocol,
    _slide_newest,
    find_slip,
    force_ratio,
    is_slip,
    onset_mu,
    peak_mu,
    push_direction,
    slide,
    slide_reference,
)
from rig.kinematics import LegKinematics

P = ProbeProtocol()


def test_is_slip_by_distance_or_by_speed_half_way() -> None:
    d, v = P.slip_distance_m, P.slip_speed_m_s
    assert is_slip(1.01 * d, 0.0, P) and not is_slip(0.99 * d, 0.0, P)
    assert is_slip(0.51 * d, 1.01 * v, P)  # fast, and half way there
    assert not is_slip(0.49 * d, 10 * v, P)  # fast but not yet half way: noise
    np.testing.assert_array_equal(is_slip(np.array([0.0, 2 * d]), np.array([0.0, 0.0]), P), [False, True])


def test_force_ratio_and_direction() -> None:
    f = np.array([[3.0, 4.0, 25.0], [3.0, 4.0, 5.0], [1.0, 0.0, 0.0]])
    np.testing.assert_allclose(force_ratio(f, 12.5), [0.2, np.nan, np.nan])  # a collapsed F_z means nothing
    # the ground pushes +x on the foot: the foot pushes -x
    assert np.cos(push_direction(np.array([1.0, 0.0, 20.0]))) == pytest.approx(-1.0)
    assert push_direction(np.array([0.0, -2.0, 20.0])) == pytest.approx(np.pi / 2)


def test_slide_distance_speed_direction_and_stamp() -> None:
    t = np.arange(0, 100_000_000, 5_000_000)  # 200 Hz for 0.1 s
    xy = np.stack([0.05 * t * 1e-9, np.zeros(len(t))], axis=-1)  # 5 cm/s along +x
    dist, speed = slide(t, xy, xy[0])
    np.testing.assert_allclose(dist, 0.05 * t * 1e-9)
    assert np.all(speed[t < SPEED_SPAN_NS] == 0.0)  # no frame 20 ms older yet
    np.testing.assert_allclose(speed[t >= SPEED_SPAN_NS], 0.05)
    found = find_slip(t, xy, slide_reference(t, xy, 0), 1, P)
    assert found is not None and found[2] == pytest.approx(0.0)  # along +x
    # the reference is the mean of the phase's first 25 ms (0.5 mm along); 1.5 mm beyond it, at 40 ms, the
    # speed is past 30 mm/s: the stamp is interpolated there
    assert found[1] == pytest.approx(40_000_000, abs=1_000_000)


def test_peak_mu_is_the_best_windowed_mean() -> None:
    mu = np.array([0.1, 0.5, 0.5, 0.2, 0.9, np.nan, np.nan, np.nan, 0.3])
    assert peak_mu(mu, 1) == pytest.approx(0.9)
    # windows of 4 need 2 valid samples: (0.2 + 0.9) / 2 beats the full windows, [0.9, NaN x 3] does not count
    assert peak_mu(mu, 4) == pytest.approx(0.55)
    assert np.isnan(peak_mu(np.full(5, np.nan), 2))


def test_onset_mu_takes_the_push_towards_the_slip() -> None:
    """The F_T direction turns; the foot gives way towards +y. The onset μ_F is the peak of the turn's samples
    that pushed within the sector around the slip direction, not the largest ratio overall."""
    n = 400
    t = np.arange(n) * 1_000_000  # 1 kHz, 0.4 s: two turns at 5 Hz
    direction = 2 * np.pi * 5 * t * 1e-9
    off = lambda centre: np.abs(np.angle(np.exp(1j * (direction - centre))))  # noqa: E731
    # plateaus wider than the 12 deg sector plus the 10 ms mean (18 deg at 5 Hz)
    mu = np.where(off(np.pi / 2) < np.radians(35), 0.6, 0.4)
    mu[off(-np.pi / 2) < np.radians(35)] = 0.9  # the opposite side held more
    assert onset_mu(mu, direction, t, np.pi / 2, int(t[-1]), 5.0) == pytest.approx(0.6)
    assert onset_mu(mu, direction, t, -np.pi / 2, int(t[-1]), 5.0) == pytest.approx(0.9)


def test_slip_stamp_and_onset_do_not_depend_on_the_epoch() -> None:
    """The same frames and samples stamped from 0 or from a date give the same slip stamp (relative) and the same
    μ_F, to the bit: as floats, ns since 1970 step by 256 ns, which moved sim labels between runs by up to 1e-6."""
    rng = np.random.default_rng(3)
    t = np.arange(0, 400_000_000, 5_000_000) + rng.integers(0, 40_000, 80)  # 200 Hz, jittered
    xy = np.stack([np.where(t > 200_000_000, 0.04 * (t - 200_000_000) * 1e-9, 0.0), np.zeros(len(t))], axis=-1)
    xy += rng.normal(0, 5e-5, xy.shape)
    ts = np.arange(0, 400_000_000, 1_000_000) + 333  # the F/T's samples, 1 kHz
    mu = 0.3 + 0.2 * ts * 1e-9 + rng.normal(0, 0.01, len(ts))
    direction = 2 * np.pi * 5 * ts * 1e-9
    results = []
    for epoch in (0, 1_798_164_084_964_200_123):
        found = find_slip(t + epoch, xy, slide_reference(t + epoch, xy, epoch), 3, P)
        assert found is not None
        results.append((found[0], found[1] - epoch, found[2],
                        onset_mu(mu, direction, ts + epoch, found[2], found[1], 5.0)))
    assert results[0] == results[1]


@pytest.mark.parametrize("n", [1, 4])
def test_the_newest_frame_test_is_the_whole_phase_test_to_the_bit(n: int) -> None:
    """The prober asks each new frame alone (`last`); its slide, speed and slip are the bits the whole phase's
    arrays give for that frame, one point or one reference a frame, through a slide that starts in the phase."""
    rng = np.random.default_rng(n)
    t = np.cumsum(rng.integers(4_000_000, 6_000_000, 160)) + 1_798_164_084_964_200_123
    walk = np.cumsum(rng.normal(0, 2e-5, (160, 3)), axis=0)
    walk[100:, 0] += 0.03 * (t[100:] - t[100]) * 1e-9  # it slides from frame 100 on
    per_frame = slide_reference(t, walk, int(t[0]))
    first: dict[bool, int] = {}
    for k in range(1, len(t) + 1):
        for one_point, reference in ((True, walk[0]), (False, per_frame[:k])):
            dist, speed = slide(t[:k], walk[:k], reference, n)
            assert (dist[-1], speed[-1]) == _slide_newest(t[:k], walk[:k], reference, n)
            found = find_slip(t[:k], walk[:k], reference, n, P, last=True)
            assert (found is not None) == bool(is_slip(dist[-1], speed[-1], P))
            if found is not None and one_point not in first:  # the prober stops here: the whole test agrees
                first[one_point] = k
                assert found == find_slip(t[:k], walk[:k], reference, n, P)
    assert all(100 < k < 160 for k in first.values()) and len(first) == 2  # it slid after frame 100


@pytest.fixture(scope="module")
def kin() -> LegKinematics:
    return LegKinematics()


def test_foot_controller_is_gravity_plus_jacobian_transpose_force(kin: LegKinematics) -> None:
    from rig.control import FootController

    q, qd = np.array([0.1, 0.7, -1.5]), np.zeros(3)
    ctl = FootController(kin)
    p = kin.foot_position(q)
    target = p + np.array([0.01, 0.0, -0.002])
    tau = ctl.torques(q, qd, target)
    f = ctl.kp * (target - p)  # stiffness on every axis, no velocity
    np.testing.assert_allclose(tau, kin.gravity_torques(q) + kin.jacobian(q).T @ f, atol=1e-9)
    np.testing.assert_allclose(ctl.last_force, f)
    # z on force: the open-loop command, then the integral closes it on the measured force
    down = np.array([0.0, 0.0, -25.0])
    ctl.torques(q, qd, target, down, (False, False, True), measured=np.array([0.0, 0.0, -20.0]))
    assert ctl.last_force[2] == pytest.approx(-25.0 + ctl.ki_force * -5.0)
    assert ctl.last_force[0] == pytest.approx(f[0])
    ctl.torques(q, qd, target, down, (False, False, True), force_bound=10.0)
    assert np.linalg.norm(ctl.last_force) == pytest.approx(10.0)  # a bound caps the whole force


def test_foot_controller_integral_is_bounded(kin: LegKinematics) -> None:
    from rig.control import FootController

    q = np.array([0.0, 0.8, -1.6])
    ctl = FootController(kin)
    for _ in range(10_000):  # a foot that slides never reaches the force: the integral saturates
        ctl.torques(q, np.zeros(3), kin.foot_position(q), np.array([0.0, 0.0, -25.0]), (False, False, True),
                    measured=np.zeros(3))
    assert ctl.integral[2] == pytest.approx(-ctl.integral_limit)
    assert ctl.integral[0] == 0.0

"""`analysis.detect` on forces drawn from the protocol itself, each instant known exactly: the contact spans (a
landing's bounces, a drag in a swing, a log that ends on the ground), the normal ramp's fitted start and end (a
landing spike before it, a ramp that is not the protocol's), and the rotation's start from the force's phase."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.detect import contact_spans, normal_ramp, rotation_start
from contract.probemaths import ProbeProtocol

P = ProbeProtocol()
RATE_HZ = 1000.0  # the F/T's records in these profiles
T0 = 1_700_000_000 * 10**9  # an epoch's scale: the fits must not lose it


def _t(n: int) -> np.ndarray:
    return T0 + np.arange(n, dtype=np.int64) * int(1e9 / RATE_HZ)


def _probe_fz(land_s: float = 0.2, hold_s: float = 1.0, lift: bool = True, rng: np.random.Generator | None = None,
              ramp_rate: float = P.normal_ramp_n_per_s) -> tuple[np.ndarray, dict[str, float]]:
    """F_z of one probe: air, landing at the contact threshold, settle, the normal ramp to F_zmax, a plateau,
    lift-off; and the instants (s from the first sample) the detector should find."""
    ramp_s = (P.fz_max_n - P.contact_threshold_n) / ramp_rate
    start = land_s + P.settle_s
    end = start + ramp_s
    total = end + hold_s + (0.3 if lift else 0.0)
    t = np.arange(int(total * RATE_HZ)) / RATE_HZ
    fz = np.zeros_like(t)
    on = t >= land_s
    fz[on] = P.contact_threshold_n + 0.5
    ramp = (t >= start) & (t < end)
    fz[ramp] = P.contact_threshold_n + ramp_rate * (t[ramp] - start)
    fz[(t >= end) & (t < end + hold_s)] = P.fz_max_n
    if lift:
        fz[t >= end + hold_s] = 0.0
    if rng is not None:
        fz = fz + rng.normal(0.0, 0.06, fz.shape)  # the Mini45's noise
    return fz, {"land": land_s, "start": start, "end": end, "lift": end + hold_s}


def test_a_probe_is_one_span_from_landing_to_lift_off() -> None:
    fz, at = _probe_fz(rng=np.random.default_rng(0))
    spans = contact_spans(_t(len(fz)), fz, P)
    assert len(spans) == 1
    a, b, ended = spans[0]
    assert ended and abs(a / RATE_HZ - at["land"]) < 2e-3
    assert at["lift"] < b / RATE_HZ < at["lift"] + 0.15  # off once F_z has stayed low for OFF_S


def test_a_log_that_ends_on_the_ground_ends_in_an_unfinished_span() -> None:
    fz, _ = _probe_fz(lift=False)
    spans = contact_spans(_t(len(fz)), fz, P)
    assert len(spans) == 1 and spans[0][2] is False and spans[0][1] == len(fz) - 1


def test_bounces_on_landing_join_one_span_and_a_drag_in_a_swing_is_none() -> None:
    fz, _ = _probe_fz()
    bounced = fz.copy()
    land = int(0.2 * RATE_HZ)
    bounced[land + 10:land + 40] = 0.0  # off for 30 ms: a bounce, shorter than OFF_S
    assert len(contact_spans(_t(len(fz)), bounced, P)) == 1
    drag = np.zeros(2000)
    drag[500:502] = P.contact_threshold_n + 2  # 2 ms above the threshold in a swing
    assert contact_spans(_t(len(drag)), drag, P) == []


def _edge_landing(sideways_m_s: float = 0.0) -> tuple[np.ndarray, np.ndarray, int, int]:
    """A foot that comes down at the approach speed (plus `sideways_m_s` along x), touches an edge (F_z above
    the contact threshold for 3 ms), slides off it bearing nothing, and is lifted 0.9 s later: F_z, the foot's
    positions, the touch's and the lift's samples."""
    n, touch, lift = 3000, 1000, 1900
    t = np.arange(n) / RATE_HZ
    fz = np.zeros(n)
    fz[touch:touch + 3] = P.contact_threshold_n + 1.5
    foot = np.zeros((n, 3))
    foot[:, 2] = 0.05 - P.approach_speed_m_s * np.minimum(t, t[touch])
    foot[:, 0] = sideways_m_s * np.minimum(t, t[touch])
    foot[touch:lift, 2] -= 0.004 * np.minimum(1.0, (t[touch:lift] - t[touch]) / 0.05)  # slid 4 mm down the edge
    foot[lift:, 2] += 0.1 * (t[lift:] - t[lift])  # the retract lifts it
    return fz, foot, touch, lift


def test_a_foot_that_lands_on_an_edge_and_slides_off_bearing_nothing_is_a_probe() -> None:
    fz, foot, touch, lift = _edge_landing()
    assert contact_spans(_t(len(fz)), fz, P) == []  # the forces alone: 3 ms of contact, a drag's
    (a, b, ended), = contact_spans(_t(len(fz)), fz, P, foot)  # the joints: it came down as the approach does
    lifted = touch + np.flatnonzero(foot[touch:, 2] >= foot[touch, 2] + P.retract_clearance_m)[0]
    assert a == touch and b == lifted and lift < b and ended
    fz, foot, _, _ = _edge_landing(sideways_m_s=0.2)  # the same touch while moving sideways: a drag in a swing
    assert contact_spans(_t(len(fz)), fz, P, foot) == []


def test_a_leg_that_starts_on_the_ground_beyond_the_force_limit_is_no_probe() -> None:
    fz = np.full(3000, P.force_limit_n + 50.0)
    fz[1000:] = 0.0
    assert contact_spans(_t(len(fz)), fz, P) == []


def test_the_normal_ramp_is_found_where_the_line_meets_the_threshold_and_the_plateau() -> None:
    fz, at = _probe_fz(rng=np.random.default_rng(1))
    t = _t(len(fz))
    a, b, _ = contact_spans(t, fz, P)[0]
    found = normal_ramp(t, fz, a, b, P)
    assert found is not None
    start, end = ((x - T0) * 1e-9 for x in found)
    assert abs(start - at["start"]) < 2e-3 and abs(end - at["end"]) < 2e-3, (start, end, at)


def test_a_landing_spike_past_fz_max_is_not_the_ramp() -> None:
    fz, at = _probe_fz(rng=np.random.default_rng(2))
    land = int(at["land"] * RATE_HZ)
    fz[land + 5:land + 9] = P.fz_max_n + 3.0  # the foot bounces on an edge as it lands
    t = _t(len(fz))
    a, b, _ = contact_spans(t, fz, P)[0]
    found = normal_ramp(t, fz, a, b, P)
    assert found is not None and abs((found[0] - T0) * 1e-9 - at["start"]) < 2e-3


def test_a_ramp_that_is_not_the_protocols_is_refused() -> None:
    fz, _ = _probe_fz(ramp_rate=P.normal_ramp_n_per_s * 4)  # four times too steep: not this protocol's probe
    t = _t(len(fz))
    a, b, _ = contact_spans(t, fz, P)[0]
    assert normal_ramp(t, fz, a, b, P) is None


@pytest.mark.parametrize("delay_s", [0.0, 0.0123, 0.0371])
def test_the_rotations_start_is_read_from_the_forces_phase(delay_s: float) -> None:
    """F_T turning at rotation_hz from start_direction_rad, begun `delay_s` after the instant given: found to a
    fraction of a ms, whatever the magnitude's ramp."""
    n = 400
    t = _t(n)
    s = np.arange(n) / RATE_HZ - delay_s
    theta = P.start_direction_rad + 2 * np.pi * P.rotation_hz * s
    magnitude = 0.05 + P.tangential_ramp_per_s * P.fz_max_n * np.clip(s, 0, None)
    force = np.column_stack([-magnitude * np.cos(theta), -magnitude * np.sin(theta), np.full(n, -P.fz_max_n)])
    force += np.random.default_rng(3).normal(0, 0.06, force.shape)
    found = rotation_start(t, force, int(t[0]), P)
    assert found is not None and abs(found - delay_s) < 5e-4, (found, delay_s)


def test_no_rotation_no_start() -> None:
    t = _t(400)
    force = np.zeros((400, 3))
    assert rotation_start(t, force, int(t[0]), P) is None
    assert rotation_start(t, force, int(t[0]), P.model_copy(update={"rotation_hz": 0.0})) is None

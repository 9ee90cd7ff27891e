"""The emulated drives' state as arrays and their model as compiled kernels over every drive at once.

One column per drive (node order), one row per quantity: the CiA 402 state machine's state and latched targets,
the motor's applied torque and current, the gear's backlash gap, the encoder. ``sim`` mode's drives
(`rig.sim.devices.SimDrives`) run a whole SYNC cycle here in one call (`DriveBank.sync`), and both ``sim`` and the
twin run the motor model for every physics step in one call (`DriveBank.torques`). The twin's CAN bus
(`rig.sim.canbus.DriveNetwork`) latches every drive's received RPDOs at a SYNC in one call (`sync_received`); its
nodes' protocol objects (`rig.sim.canopen.EmulatedDrive`) read and write the same arrays for their SDOs.

The maths are the per-drive Python model's, operation for operation (the same IEEE results: the labels of a
session do not move): current = torque / (k_t gear), clipped to the current limit; the torque fades to zero above
the speed limit; the encoder reads the motor side through the backlash, quantised to its counts; targets and
feedback pass through the PDOs' quantisation (per mille of rated torque and current, encoder counts).
"""

from __future__ import annotations

import numba
import numpy as np

from rig.drives import canopen as co
from rig.drives.config import JointDrive

# float state rows
Q, QD, TORQUE, CURRENT, GAP, TARGET_TORQUE, TARGET_POSITION, TORQUE_OFFSET, LAST_RPDO_T = range(9)
# integer state rows
STATE, CONTROLWORD, MODE, ERROR_CODE = range(4)
# constant rows
K, MAX_CURRENT, MAX_VELOCITY, HALF_BACKLASH, POSITION_GAIN, VELOCITY_GAIN, COUNTS_PER_RAD, RATED_TORQUE, \
    RATED_CURRENT = range(9)
# what a SYNC's TPDOs carry (rows of `DriveBank.latched`), quantised as on the wire
TPDO_STATUSWORD, TPDO_MODE, TPDO_TORQUE, TPDO_CURRENT, TPDO_POSITION, TPDO_VELOCITY = range(6)

_ENABLED, _FAULT = int(co.State.OPERATION_ENABLED), int(co.State.FAULT)
_TARGET_REACHED = co.SW_TARGET_REACHED
_CSP, _CST = int(co.Mode.CSP), int(co.Mode.CST)
# CiA 402's state machine as a table: next_state depends on the controlword's low byte and the previous one's
# fault-reset bit only
NEXT_STATE = np.array([[[co.next_state(co.State(s), cw, prev << 7) for prev in (0, 1)] for cw in range(256)]
                       for s in range(len(co.State))], dtype=np.int64)
STATUSWORDS = np.array([co.statusword(co.State(s)) for s in range(len(co.State))], dtype=np.int64)
_BAD_VALUE = -1  # what `sync` returns for a target no PDO can carry (NaN or infinite)


class DriveBank:
    """Every emulated drive's state (`f`, `i`) and model constants (`c`): one column per drive."""

    def __init__(self, nodes: list[JointDrive]) -> None:
        n = len(nodes)
        self.nodes = nodes
        self.f = np.zeros((9, n))
        self.f[LAST_RPDO_T] = np.nan  # no RPDO yet: the watchdog waits for the first
        self.i = np.zeros((4, n), dtype=np.int64)
        self.i[STATE] = int(co.State.SWITCH_ON_DISABLED)
        self.i[MODE] = int(co.Mode.NONE)
        self.c = np.array([[d.torque_constant * d.gear_ratio for d in nodes], [d.max_current for d in nodes],
                           [d.max_velocity for d in nodes], [d.backlash / 2.0 for d in nodes],
                           [d.position_gain for d in nodes], [d.velocity_gain for d in nodes],
                           [d.counts_per_rad for d in nodes], [d.rated_torque for d in nodes],
                           [d.rated_current for d in nodes]], dtype=float).reshape(9, n)
        self.per_mille = 1000 / self.c[RATED_TORQUE]  # a joint torque in per mille of the rated torque
        self.latched = np.zeros((6, n), dtype=np.int64)  # the last SYNC's TPDO values
        self.torque_out = np.zeros(n)
        self._tpdo = np.zeros(6, dtype=np.int64)  # tpdo_values' scratch

    @classmethod
    def compile(cls) -> None:
        """Every kernel compiled, or loaded from numba's cache, with the types the bench passes."""
        bank = cls([JointDrive(node_id=1, joint="hip_abduction")])
        words = np.array([[0], [int(co.Mode.CST)]], dtype=np.int64)
        bank.sync(np.zeros((5, 1)), words, 0.0, np.zeros(1), np.zeros(1))
        bank.torques(np.zeros(1), np.zeros(1))
        bank.feedback(np.zeros((4, 1)), np.zeros((3, 1), dtype=np.int64))
        bank.watchdog_expired(0.0, 0.05)
        bank.tpdo_values(0)
        latch_row(bank.f, bank.i, bank.c, NEXT_STATE, 0, 0, 0, 0, 0)
        received, present = np.zeros((1, 4, 8), dtype=np.int64), np.zeros((1, 4), dtype=np.bool_)
        slots, counts = np.full((1, 4, 8), -1, dtype=np.int64), np.zeros((1, 4), dtype=np.int64)
        apply_received(bank.f, bank.i, bank.c, bank.per_mille, NEXT_STATE, received, present, slots, counts, 0)
        sync_received(bank.f, bank.i, bank.c, bank.per_mille, NEXT_STATE, STATUSWORDS, received, present, slots,
                      counts, np.ones(1, dtype=np.bool_), bank.latched, np.zeros(1, dtype=np.bool_))

    def torques(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """The torque every drive applies for the joints' positions and velocities now (one physics step)."""
        motor_torques(self.f, self.i, self.c, q, qd, self.torque_out)
        return self.torque_out

    def sync(self, command: np.ndarray, command_words: np.ndarray, now: float, q: np.ndarray,
             qd: np.ndarray) -> None:
        """A SYNC of ``sim`` mode: every drive latches its RPDOs' targets (`rig.drives.base` command arrays,
        quantised as the PDOs carry them) at time `now`, and `latched` holds what its TPDOs carry."""
        bad = sync_cycle(self.f, self.i, self.c, self.per_mille, NEXT_STATE, STATUSWORDS, command, command_words,
                         now, q, qd, self.latched)
        if bad >= 0:
            node = self.nodes[bad]
            raise ValueError(f"drive {node.node_id} ({node.joint}): a non-finite target no PDO can carry "
                             f"(torque {command[2, bad]}, position {command[0, bad]}, offset {command[4, bad]})")

    def tpdo_values(self, k: int) -> tuple[int, int, int, int, int, int]:
        """What drive `k`'s TPDO1 and TPDO2 carry now: statusword, mode, torque and current (per mille of
        rated), position and velocity (encoder counts)."""
        tpdo_row(self.f, self.i, self.c, STATUSWORDS, k, self._tpdo)
        sw, mode, torque, current, position, velocity = self._tpdo.tolist()
        return sw, mode, torque, current, position, velocity

    def encoder_position(self, k: int) -> float:
        return float(_encoder(self.f, self.c, k))

    def watchdog_expired(self, now: float, watchdog_s: float) -> list[int]:
        """Columns of the enabled drives whose last RPDO is older than `watchdog_s`."""
        mask = _expired(self.f, self.i, now, watchdog_s)
        return [k for k in range(self.f.shape[1]) if mask >> k & 1] if mask else []

    def feedback(self, state: np.ndarray, status: np.ndarray) -> int:
        """The latched TPDO values into a `rig.drives.base.Drives`' state and status arrays, as its master
        decodes them; a bit mask of the drives whose error code differs from the one `status` had."""
        return _feedback(self.latched, self.i, self.c, state, status)


@numba.njit(cache=True)
def _clamp_int(v: float, lo: int, hi: int) -> int:
    """A PDO's integer field: Python's round (half to even), saturated to the field's range."""
    r = np.rint(v)
    if r < lo:
        return lo
    if r > hi:
        return hi
    return int(r)


@numba.njit(cache=True)
def _i16(v: float) -> int:
    return _clamp_int(v, -32768, 32767)


@numba.njit(cache=True)
def _i32(v: float) -> int:
    return _clamp_int(v, -(2**31), 2**31 - 1)


@numba.njit(cache=True)
def _encoder(f: np.ndarray, c: np.ndarray, k: int) -> float:
    cpr = c[COUNTS_PER_RAD, k]
    return np.rint((f[Q, k] + f[GAP, k]) * cpr) / cpr


@numba.njit(cache=True)
def motor_torques(f: np.ndarray, i: np.ndarray, c: np.ndarray, q: np.ndarray, qd: np.ndarray,
                  out: np.ndarray) -> None:
    """`rig.sim.canopen.EmulatedDrive`'s motor model for every drive: the torque each applies now."""
    for k in range(f.shape[1]):
        f[Q, k], f[QD, k] = q[k], qd[k]
        mode = i[MODE, k]
        if i[STATE, k] != _ENABLED:
            demand = 0.0
        elif mode == _CSP:
            demand = c[POSITION_GAIN, k] * (f[TARGET_POSITION, k] - _encoder(f, c, k)) \
                - c[VELOCITY_GAIN, k] * qd[k] + f[TORQUE_OFFSET, k]
        elif mode == _CST:
            demand = f[TARGET_TORQUE, k] + f[TORQUE_OFFSET, k]
        else:
            demand = 0.0
        gain, limit = c[K, k], c[MAX_CURRENT, k]
        current = max(-limit, min(limit, demand / gain))
        torque = current * gain
        v, vmax = qd[k], c[MAX_VELOCITY, k]
        if abs(v) > vmax and torque * v > 0:
            torque *= max(0.0, 2.0 - abs(v) / vmax)  # the drive's speed limiter
        f[CURRENT, k], f[TORQUE, k] = torque / gain, torque
        b = c[HALF_BACKLASH, k]
        f[GAP, k] = b * np.tanh(torque / 0.05) if b > 0 else 0.0
        out[k] = torque


@numba.njit(cache=True)
def latch_row(f: np.ndarray, i: np.ndarray, c: np.ndarray, next_state: np.ndarray, k: int, controlword: int,
              mode: int, torque_pm: int, offset_pm: int) -> bool:
    """What a SYNC does with drive `k`'s received RPDO1 (torques in per mille of rated); True if it cleared a
    fault."""
    was_fault = i[STATE, k] == _FAULT
    i[STATE, k] = next_state[i[STATE, k], controlword & 0xFF, (i[CONTROLWORD, k] >> 7) & 1]
    cleared = was_fault and i[STATE, k] != _FAULT
    if cleared:
        i[ERROR_CODE, k] = 0
    i[CONTROLWORD, k], i[MODE, k] = controlword, mode
    rated = c[RATED_TORQUE, k]
    f[TARGET_TORQUE, k], f[TORQUE_OFFSET, k] = torque_pm * rated / 1000, offset_pm * rated / 1000
    return cleared


@numba.njit(cache=True)
def tpdo_row(f: np.ndarray, i: np.ndarray, c: np.ndarray, statuswords: np.ndarray, k: int, out: np.ndarray) -> None:
    cpr, encoder = c[COUNTS_PER_RAD, k], _encoder(f, c, k)
    sw = statuswords[i[STATE, k]]
    if i[STATE, k] == _ENABLED and i[MODE, k] == _CSP and abs(f[TARGET_POSITION, k] - encoder) < 0.01:
        sw |= _TARGET_REACHED
    out[TPDO_STATUSWORD], out[TPDO_MODE] = sw, i[MODE, k]
    out[TPDO_TORQUE] = _i16(1000 * f[TORQUE, k] / c[RATED_TORQUE, k])
    out[TPDO_CURRENT] = _i16(1000 * f[CURRENT, k] / c[RATED_CURRENT, k])
    out[TPDO_POSITION], out[TPDO_VELOCITY] = _i32(encoder * cpr), _i32(f[QD, k] * cpr)


# what the twin's RPDOs carry, as `received` codes an object (`RPDO_SLOT`): -1 for what a SYNC does not latch
RX_CONTROLWORD, RX_MODE, RX_TORQUE, RX_OFFSET, RX_POSITION = range(5)
RPDO_SLOT = {0x6040: RX_CONTROLWORD, 0x6060: RX_MODE, 0x6071: RX_TORQUE, 0x60B2: RX_OFFSET, 0x607A: RX_POSITION}


@numba.njit(cache=True)
def apply_received(f: np.ndarray, i: np.ndarray, c: np.ndarray, per_mille: np.ndarray, next_state: np.ndarray,
                   values: np.ndarray, present: np.ndarray, slots: np.ndarray, counts: np.ndarray, k: int) -> bool:
    """What drive `k`'s received RPDOs do (`present[k, n]`: RPDO n's `values[k, n]`, its objects' `slots`), merged
    in RPDO order as CiA 301 maps them; what an RPDO does not carry stays as it was. True if the controlword
    cleared a fault. The present flags are cleared."""
    has = np.zeros(5, dtype=np.bool_)
    got = np.zeros(5, dtype=np.int64)
    for n in range(present.shape[1]):
        if present[k, n]:
            present[k, n] = False
            for e in range(counts[k, n]):
                slot = slots[k, n, e]
                if slot >= 0:
                    has[slot], got[slot] = True, values[k, n, e]
    if has[RX_POSITION]:
        f[TARGET_POSITION, k] = got[RX_POSITION] / c[COUNTS_PER_RAD, k]
    pm = per_mille[k]
    torque = got[RX_TORQUE] if has[RX_TORQUE] else int(np.rint(f[TARGET_TORQUE, k] * pm))
    offset = got[RX_OFFSET] if has[RX_OFFSET] else int(np.rint(f[TORQUE_OFFSET, k] * pm))
    if has[RX_CONTROLWORD]:
        mode = got[RX_MODE] if has[RX_MODE] else i[MODE, k]
        return latch_row(f, i, c, next_state, k, got[RX_CONTROLWORD], mode, torque, offset)
    if has[RX_MODE]:
        i[MODE, k] = got[RX_MODE]
    f[TARGET_TORQUE, k], f[TORQUE_OFFSET, k] = torque / pm, offset / pm
    return False


@numba.njit(cache=True)
def sync_received(f: np.ndarray, i: np.ndarray, c: np.ndarray, per_mille: np.ndarray, next_state: np.ndarray,
                  statuswords: np.ndarray, values: np.ndarray, present: np.ndarray, slots: np.ndarray,
                  counts: np.ndarray, answering: np.ndarray, latched: np.ndarray, cleared: np.ndarray) -> None:
    """A SYNC on the twin's bus: every answering drive (NMT OPERATIONAL) latches the RPDOs it received since the
    last (`apply_received`; `cleared[k]`: it cleared a fault), and `latched` holds what its TPDOs carry."""
    out = np.empty(6, dtype=np.int64)
    for k in range(f.shape[1]):
        cleared[k] = False
        if not answering[k]:
            continue
        for n in range(present.shape[1]):
            if present[k, n]:
                cleared[k] = apply_received(f, i, c, per_mille, next_state, values, present, slots, counts, k)
                break
        tpdo_row(f, i, c, statuswords, k, out)
        latched[:, k] = out


@numba.njit(cache=True)
def sync_cycle(f: np.ndarray, i: np.ndarray, c: np.ndarray, per_mille: np.ndarray, next_state: np.ndarray,
               statuswords: np.ndarray, command: np.ndarray, words: np.ndarray, now: float, q: np.ndarray,
               qd: np.ndarray, latched: np.ndarray) -> int:
    """Every drive: its targets latched from the command arrays (`rig.drives.base`: position, -, torque, -,
    offset; controlword, mode), its TPDO values captured; -1, or the first drive whose target is not finite."""
    out = np.empty(6, dtype=np.int64)
    for k in range(f.shape[1]):
        torque, offset, position = command[2, k], command[4, k], command[0, k]
        mode = words[1, k]
        if not (np.isfinite(torque) and np.isfinite(offset)) or (mode == _CSP and not np.isfinite(position)):
            return k
        f[Q, k], f[QD, k] = q[k], qd[k]
        latch_row(f, i, c, next_state, k, words[0, k], mode, _i16(torque * per_mille[k]), _i16(offset * per_mille[k]))
        if mode == _CSP:
            cpr = c[COUNTS_PER_RAD, k]
            f[TARGET_POSITION, k] = _i32(position * cpr) / cpr
        f[LAST_RPDO_T, k] = now
        tpdo_row(f, i, c, statuswords, k, out)
        latched[:, k] = out
    return _BAD_VALUE


@numba.njit(cache=True)
def _expired(f: np.ndarray, i: np.ndarray, now: float, limit: float) -> int:
    mask = 0
    for k in range(f.shape[1]):
        if i[STATE, k] == _ENABLED and now - f[LAST_RPDO_T, k] > limit:  # NaN (no RPDO yet): never
            mask |= 1 << k
    return mask


@numba.njit(cache=True)
def _feedback(latched: np.ndarray, i: np.ndarray, c: np.ndarray, state: np.ndarray, status: np.ndarray) -> int:
    """`rig.drives.base` rows: state POSITION, VELOCITY, TORQUE, CURRENT; status STATUSWORD, MODE, ERROR_CODE. The
    error codes are left to the caller (an EMCY's report), the others in the master's order of operations."""
    changed = 0
    for k in range(latched.shape[1]):
        if i[ERROR_CODE, k] != status[2, k]:
            changed |= 1 << k
        status[0, k], status[1, k] = latched[TPDO_STATUSWORD, k], latched[TPDO_MODE, k]
        counts = c[COUNTS_PER_RAD, k]
        state[0, k], state[1, k] = latched[TPDO_POSITION, k] / counts, latched[TPDO_VELOCITY, k] / counts
        state[2, k] = latched[TPDO_TORQUE, k] * c[RATED_TORQUE, k] / 1000
        state[3, k] = latched[TPDO_CURRENT, k] * c[RATED_CURRENT, k] / 1000
    return changed

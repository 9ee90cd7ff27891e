"""Where the rig's time comes from: simulated (lock-step) or the wall clock (real-time)."""

from __future__ import annotations

import gc
import time
from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from rig.sim.bench import SimBench


def freeze_heap() -> None:
    """Before a real-time loop: collect once, then move every live object to the permanent generation, so the
    cyclic collector's full passes never scan them inside the loop. Measured here: a full collection takes
    51 ms with the rig's modules loaded and 119 ms with the analysis stack too (a drive's watchdog is 50 ms);
    after the freeze, 0.01 ms."""
    gc.collect()
    gc.freeze()


IDLE_MARGIN_S = 3e-4  # the slack's work stops this long before the next tick: a batch of rows takes up to ~0.3 ms
Idle = Callable[[float], None]  # work for the period's slack, until a time.monotonic() deadline


class Clock(ABC):
    runs_idle = False  # advance() runs its `idle` work in the period's slack

    @abstractmethod
    def now_ns(self) -> int:
        """Acquisition time stamp for logs: ns since the Unix epoch."""

    @abstractmethod
    def advance(self, dt: float, idle: Idle | None = None) -> None:
        """Let `dt` seconds pass: one control period. A paced clock runs `idle` in the period's slack first."""

    def wait_for_devices(self, dt: float) -> None:
        """Start-up, before the session's time begins: let the devices answer (an SDO, say). The wall clock
        waits `dt`; simulated time holds the world still meanwhile, as a rig's leg rests on its stand."""
        self.advance(dt)


class WallClock(Clock):
    """Real-time: ticks paced by the wall clock; records how late each tick was."""

    runs_idle = True

    def __init__(self) -> None:
        self._next: float | None = None
        self.lateness: list[float] = []

    def now_ns(self) -> int:
        return time.time_ns()

    def advance(self, dt: float, idle: Idle | None = None) -> None:
        now = time.monotonic()
        if self._next is None:
            self._next = now
        self._next += dt
        if idle is not None and self._next - now > IDLE_MARGIN_S:
            idle(self._next - IDLE_MARGIN_S)
            now = time.monotonic()
        delay = self._next - now
        if delay > 0:
            time.sleep(delay)
            self.lateness.append(max(0.0, time.monotonic() - self._next))
        else:
            self.lateness.append(-delay)
            if -delay > 10 * dt:  # hopelessly behind (a debugger, a stall): resynchronise
                self._next = now

    def late_fraction(self, threshold: float) -> float:
        return float(np.mean(np.asarray(self.lateness) > threshold)) if self.lateness else 0.0


class LockstepClock(Clock):
    """Simulated time: advancing the clock steps the simulation, as fast as the machine allows, or with
    `paced` no faster than the wall clock (to watch a simulated session as it would run)."""

    def __init__(self, twin: SimBench, paced: bool = False) -> None:
        self.twin = twin
        self.paced = paced
        self._start: float | None = None
        self._elapsed = 0.0
        self._now = (-1, 0)  # (steps, ns): simulated time moves only when the simulation steps

    def now_ns(self) -> int:
        steps = self.twin.steps
        if self._now[0] != steps:  # asked ~15 times per tick, computed once
            self._now = (steps, self.twin.now_ns())
        return self._now[1]

    def wait_for_devices(self, dt: float) -> None:
        self.twin.answer()

    def advance(self, dt: float, idle: Idle | None = None) -> None:
        self.twin.step(dt)
        if self.paced:
            if self._start is None:
                self._start = time.monotonic()
            self._elapsed += dt
            delay = self._start + self._elapsed - time.monotonic()
            if delay > 0:
                time.sleep(delay)

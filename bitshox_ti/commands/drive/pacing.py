"""Simulated time kept on a clock: the real one (``WallClock``), or a fake one in tests, and the
``Pacer`` that holds the physics to it."""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable
from typing import Any

LAG_TOLERANCE = 0.1  # [s] behind the wall clock before the session says it cannot keep up
BEHIND_REPORT_EVERY = 5.0  # [s] of wall time between "falling behind" messages


class WallClock:
    """The real clock (``now`` [s], ``sleep``); tests use a fake one with the same two methods."""

    now = staticmethod(time.perf_counter)
    sleep = staticmethod(time.sleep)


class Pacer:
    """Simulated time kept on a clock. ``wait(t_sim)`` sleeps until the clock reaches ``t_sim``
    (from where pacing began): each control step starts on time and the physics is never more than
    one control step ahead of the clock. When the machine cannot keep up (more than ``tolerance``
    behind) the pacing starts again from now: the session carries on in slow motion rather than
    racing to catch up, and ``on_behind(message)`` is told (at most every ``report_every`` s)."""

    def __init__(self, clock: Any, t_sim: float, *, tolerance: float = LAG_TOLERANCE,
                 report_every: float = BEHIND_REPORT_EVERY, on_behind: Callable[[str], None] | None = None):
        self.clock = clock
        self.tolerance, self.report_every = tolerance, report_every
        self.on_behind = on_behind
        self.anchor_wall, self.anchor_sim = clock.now(), t_sim
        self.start_wall, self.start_sim = self.anchor_wall, t_sim
        self.times_behind = 0
        self.seconds_lost = 0.0
        self.max_lag = 0.0
        self._last_report = -math.inf
        self._window: deque[tuple[float, float]] = deque()

    def restart(self, t_sim: float) -> None:
        """Pace from now on (e.g. after the first step, which compiles the kernel)."""
        self.anchor_wall, self.anchor_sim = self.clock.now(), t_sim
        self.start_wall, self.start_sim = self.anchor_wall, t_sim
        self._window.clear()

    def wait(self, t_sim: float) -> None:
        target = self.anchor_wall + (t_sim - self.anchor_sim)
        now = self.clock.now()
        behind = False
        if now < target:
            self.clock.sleep(target - now)
            now = target
        else:
            lag = now - target
            self.max_lag = max(self.max_lag, lag)
            if lag > self.tolerance:
                self.times_behind += 1
                self.seconds_lost += lag
                self.anchor_wall, self.anchor_sim = now, t_sim
                behind = True
        self._window.append((now, t_sim))
        while len(self._window) > 2 and now - self._window[0][0] > 2.0:
            self._window.popleft()
        if behind and self.on_behind is not None and now - self._last_report >= self.report_every:
            self._last_report = now
            self.on_behind(f"falling behind real time at t = {t_sim:.1f} s: the simulation runs at x{self.real_time_factor():.2f} "
                           f"({self.seconds_lost:.1f} s lost so far); fewer --cars or a lower --hz would keep up")

    def real_time_factor(self) -> float:
        """Simulated over clock time, over the last ~2 s of it (1 until there are two samples)."""
        if len(self._window) < 2:
            return 1.0
        (w0, s0), (w1, s1) = self._window[0], self._window[-1]
        return (s1 - s0) / (w1 - w0) if w1 > w0 else 1.0

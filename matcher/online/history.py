"""The online engine's last seconds of wheel odometry, one row per step (for the per-step cost).

Two consumers read the same steps: the GNSS gate takes each step's Δs and dead-reckoning Δφ
once the fix it precedes has come (a fix is checked against the odometry up to its *epoch*,
8.1 time referencing, not up to its late arrival), and the engine interpolates the measured
arclength at a fix's epoch. Both keep a suffix of the step sequence, the gate's never longer
than the arclength history's, so one set of plain lists with two start indices holds both:
a step costs four list appends instead of two tuples in two deques, and the gate gets its
steps as a row range of two lists, handed over by the history itself.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from matcher.online.gating import GnssGate

__all__ = ["OdometryHistory"]

#: the lists are cut back once this many rows lie before the arclength history's start
_COMPACT_ROWS = 4096


class OdometryHistory:
    """Rows (host time, wheel Δs, dead-reckoning Δφ, measured arclength after the step);
    rows ``head:`` are the arclength history, rows ``gate_head:`` the gate's queue
    (``head <= gate_head``)."""

    __slots__ = ("dphi", "ds", "gate_head", "head", "s", "t")

    def __init__(self) -> None:
        self.t: list[int] = []
        self.ds: list[float] = []
        self.dphi: list[float] = []
        self.s: list[float] = []
        self.head = 0
        self.gate_head = 0

    def append(self, t_ns: int, ds: float, dphi: float, s: float) -> None:
        self.t.append(t_ns)
        self.ds.append(ds)
        self.dphi.append(dphi)
        self.s.append(s)

    def extend(self, t_ns: list[int], ds: list[float], dphi: list[float], s: list[float]
               ) -> None:
        self.t.extend(t_ns)
        self.ds.extend(ds)
        self.dphi.extend(dphi)
        self.s.extend(s)

    def release(self, gate: GnssGate, until_ns: int, inclusive: bool = True) -> None:
        """Hand the gate the queued steps up to ``until_ns`` (``inclusive=False``: before
        it), in order, in one :meth:`GnssGate.odometry_many`: the queue is taken from its
        start while the times qualify (a step after a later one stays, as in a FIFO)."""
        t, g, n = self.t, self.gate_head, len(self.t)
        start = g
        if inclusive:
            while g < n and t[g] <= until_ns:
                g += 1
        else:
            while g < n and t[g] < until_ns:
                g += 1
        if g > start:
            self.gate_head = g
            gate.odometry_many(self.ds, self.dphi, start, g)

    def age(self, gate: GnssGate, horizon_ns: int) -> None:
        """The steps older than ``horizon_ns`` leave: the gate gets those still queued, the
        arclength history forgets them."""
        t = self.t
        if self.gate_head < len(t) and t[self.gate_head] < horizon_ns:
            self.release(gate, horizon_ns, inclusive=False)
        h, n = self.head, len(t)
        while h < n and t[h] < horizon_ns:
            h += 1
        self.head = h
        if h >= _COMPACT_ROWS:
            del self.t[:h], self.ds[:h], self.dphi[:h], self.s[:h]
            self.gate_head -= h
            self.head = 0

    def first_queued_t(self, default: int) -> int:
        """Host time of the oldest step the gate has not taken yet (``default`` if none)."""
        return self.t[self.gate_head] if self.gate_head < len(self.t) else default

    def s_at(self, t_ns: int, s_now: float) -> float:
        """Measured arclength at host time ``t_ns``, interpolated between the steps around
        it (``s_now`` at or after the last step, the oldest kept before the first)."""
        t, s, h = self.t, self.s, self.head
        n = len(t)
        if n == h or t_ns >= t[-1]:
            return s_now
        for k in range(n - 1, h, -1):
            t0 = t[k - 1]
            if t0 <= t_ns:
                s0 = s[k - 1]
                return s0 + (s[k] - s0) * (t_ns - t0) / max(t[k] - t0, 1)
        return s[h]

    def queued(self) -> list[tuple[int, float, float]]:
        """The gate's queue as (t_ns, Δs, Δφ) rows (tests, diagnostics)."""
        g = self.gate_head
        return list(zip(self.t[g:], self.ds[g:], self.dphi[g:], strict=True))

    def recent(self) -> list[tuple[int, float]]:
        """The arclength history as (t_ns, s) rows (tests, diagnostics)."""
        h = self.head
        return list(zip(self.t[h:], self.s[h:], strict=True))

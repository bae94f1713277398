"""The online engine's measured-profile window as numpy arrays (for the per-epoch cost).

Every epoch slices the window (measured heading profile, Helmert similarity, turn test); a
deque of sample objects costs an ``np.fromiter`` per column per epoch instead. The samples
arrive in arclength order, so trimming the window is one ``searchsorted``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

__all__ = ["SampleWindow"]

_S, _T, _PHI_GYRO, _PHI_WHEEL = range(4)
#: queued rows written at the latest when this many have come (half a window at 0.5 m)
_MAX_PENDING = 300


class SampleWindow:
    """Samples (measured arclength s, host time t_s, integrated gyro and wheel heading) in a
    growable array with a moving start: appends are amortised O(1), the live part is a view.

    The views returned by :attr:`s`, :attr:`t_s`, :attr:`phi_gyro` are valid until the next
    append or trim (callers compute new arrays from them, never keep them).

    :meth:`extend_rows` (the file path: a sample or two per run of odometry between fixes)
    only queues its rows and trim; they are written on the next read, so the numpy calls
    come once per epoch, not once per run."""

    __slots__ = ("_buf", "_hi", "_lo", "_pending", "_pending_min")

    def __init__(self, capacity: int = 1024) -> None:
        self._buf = np.empty((4, capacity))
        self._lo = 0
        self._hi = 0
        self._pending: list[tuple[float, float, float, float]] = []
        self._pending_min = -np.inf

    def __len__(self) -> int:
        if self._pending:
            self._settle()
        return self._hi - self._lo

    def _make_room(self, k: int) -> None:
        n = self._hi - self._lo
        cap = self._buf.shape[1]
        if self._hi + k <= cap:
            return
        buf = self._buf if n + k <= cap // 2 else np.empty((4, max(2 * cap, 2 * (n + k))))
        buf[:, :n] = self._buf[:, self._lo:self._hi]
        self._buf, self._lo, self._hi = buf, 0, n

    def append(self, s: float, t_s: float, phi_gyro: float, phi_wheel: float) -> None:
        if self._pending:
            self._settle()
        self._make_room(1)
        self._buf[:, self._hi] = (s, t_s, phi_gyro, phi_wheel)
        self._hi += 1

    def extend_rows(self, rows: Sequence[tuple[float, float, float, float]],
                    s_min: float) -> None:
        """:meth:`append` for each (s, t_s, phi_gyro, phi_wheel) row, then
        :meth:`drop_before` ``s_min`` (≥ every earlier bound): queued until the next read."""
        self._pending.extend(rows)
        self._pending_min = s_min
        if len(self._pending) >= _MAX_PENDING:  # bounded when nothing reads (no GNSS)
            self._settle()

    def _settle(self) -> None:
        """Write the queued rows and apply the queued trim, in two numpy calls."""
        rows = self._pending
        k = len(rows)
        self._make_room(k)
        self._buf[:, self._hi:self._hi + k].T[:] = rows
        self._hi += k
        rows.clear()
        self.drop_before(self._pending_min)

    def drop_before(self, s_min: float) -> None:
        """Forget the samples with s < s_min (they are in arclength order)."""
        if self._pending:
            self._settle()
        self._lo += int(np.searchsorted(self._buf[_S, self._lo:self._hi], s_min, side="left"))

    @property
    def s(self) -> NDArray[np.float64]:
        return self._column(_S)

    @property
    def t_s(self) -> NDArray[np.float64]:
        return self._column(_T)

    @property
    def phi_gyro(self) -> NDArray[np.float64]:
        return self._column(_PHI_GYRO)

    @property
    def phi_wheel(self) -> NDArray[np.float64]:
        return self._column(_PHI_WHEEL)

    def _column(self, row: int) -> NDArray[np.float64]:
        """The live part of one row, the queued rows written first."""
        if self._pending:
            self._settle()
        return self._buf[row, self._lo:self._hi]

    def span(self) -> float:
        """Arclength covered, s[-1] − s[0] (0 when fewer than two samples)."""
        if self._pending:
            self._settle()
        if self._hi - self._lo < 2:
            return 0.0
        return float(self._buf[_S, self._hi - 1] - self._buf[_S, self._lo])

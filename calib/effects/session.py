"""The session clock of time-dependent effects (drift, thermal growth): which clock, and the
training session mapped to [-1, 1]."""

from __future__ import annotations

import numpy as np

from calib.utils.errors import InputError

CLOCKS = ("auto", "time_s", "seq")


class SessionClock:
    """Mixin of effects that change over the session, with options ``clock`` (``"time_s"``,
    ``"seq"`` or ``"auto"``: time_s when the table has it), ``t0`` and ``t_scale``.

    ``bind`` fixes the clock and maps the training session to ``tau`` in [-1, 1] (``t0`` its
    middle, ``t_scale`` half its length, in the clock's unit); later data are extrapolated
    with the same origin. List it before ``Effect`` among the bases.
    """

    def _check_clock(self) -> None:
        if self.clock not in CLOCKS:
            raise ValueError(f"clock must be one of {', '.join(CLOCKS)}, got {self.clock!r}")
        if self.t_scale is not None and not self.t_scale > 0:
            raise ValueError(f"t_scale must be positive, got {self.t_scale!r}")

    def _clock(self, data) -> str:
        if self.clock == "auto":
            return "time_s" if data.time_s is not None else "seq"
        return self.clock

    def check_data(self, data):
        if self._clock(data) == "time_s" and data.time_s is None:
            raise InputError(f"effect '{self.spec()}' needs the 'time_s' column", path=data.source)

    def times(self, data) -> np.ndarray:
        """Clock readings (n,) (s or seq units)."""
        return np.asarray(data.time_s if self._clock(data) == "time_s" else data.seq, dtype=float)

    def bind(self, robot, data):
        if self.clock != "auto" and self.t0 is not None and self.t_scale is not None:
            return self
        self.check_data(data)
        t = self.times(data)
        lo, hi = float(np.min(t)), float(np.max(t))
        t0 = self.t0 if self.t0 is not None else 0.5 * (lo + hi)
        ts = self.t_scale if self.t_scale is not None else (0.5 * (hi - lo) if hi > lo else 1.0)
        return type(self)(**{**self.get_params(), "clock": self._clock(data), "t0": float(t0),
                             "t_scale": float(ts)})

    def tau(self, data) -> np.ndarray:
        """Normalised session time (n,): -1 at the start, +1 at the end of the training data."""
        b = self if (self.t0 is not None and self.t_scale is not None) else self.bind(None, data)
        return (b.times(data) - b.t0) / b.t_scale

    def same_clock(self, other) -> bool:
        return (other.clock, other.t0, other.t_scale) == (self.clock, self.t0, self.t_scale)


def session_varies(data) -> bool:
    """Whether the table spans some time (time_s, else seq) at all."""
    t = np.asarray(data.time_s if data.time_s is not None else data.seq, dtype=float)
    return bool(np.ptp(t) > 0)

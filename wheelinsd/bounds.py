"""Lower and upper bounds of numeric settings, each with its reason, checked before anything starts.

A `Bound` serves the config files (`wheelinsd.daemon.config`), the source URI parameters
(`wheelinsd.sources.uri`) and the command-line options (`Bound.arg` as an argparse ``type``), so
an absurd value (a seed of -1, a segment of 0 m, a health rate of 1e9 Hz) is refused at once,
with exit status 2 and one line naming it, instead of failing (or spinning) after start.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from dataclasses import dataclass

from wheelinsd.errors import UserError


@dataclass(frozen=True)
class Bound:
    """``lo <= value <= hi`` (finite); ``zero`` (if given) says what an accepted 0 means."""

    lo: float
    hi: float
    why: str
    integer: bool = False
    zero: str = ""

    def describe(self) -> str:
        """The accepted values, e.g. ``1..4`` or ``0 (as fast as possible) or 0.01..1000``."""
        span = f"{_fmt(self.lo)}..{_fmt(self.hi)}"
        kind = "an integer" if self.integer else "a number"
        return f"0 ({self.zero}) or {kind} in {span}" if self.zero else f"{kind} in {span}"

    def problem(self, value: object) -> str | None:
        """Why ``value`` is refused, or None if it is accepted."""
        if isinstance(value, bool) or not isinstance(value, int | float):
            return f"{value!r} is not a number; expected {self.describe()}"
        if self.integer and not isinstance(value, int):
            return f"{value!r} is not an integer; expected {self.describe()}"
        if self.zero and value == 0:
            return None
        if not (math.isfinite(value) and self.lo <= value <= self.hi):
            return f"{value!r} is out of range: expected {self.describe()} ({self.why})"
        return None

    def check(self, name: str, value: object) -> None:
        """Raise UserError ``name: problem`` unless ``value`` is accepted."""
        problem = self.problem(value)
        if problem:
            raise UserError(f"{name}: {problem}")

    def arg(self) -> Callable[[str], int | float]:
        """An argparse ``type``: the parsed, checked number (a refusal is a usage error)."""
        def parse(text: str) -> int | float:
            try:
                value: int | float = int(text) if self.integer else float(text)
            except ValueError:
                raise argparse.ArgumentTypeError(
                    f"{text!r} is not {'an integer' if self.integer else 'a number'}") from None
            problem = self.problem(value)
            if problem:
                raise argparse.ArgumentTypeError(problem)
            return value

        parse.__name__ = "integer" if self.integer else "number"
        return parse


def _fmt(value: float) -> str:
    if float(value).is_integer() and abs(value) >= 2**20:
        exp = math.log2(abs(value) + 1)
        if exp.is_integer():
            return f"2**{int(exp)}-1"
        if abs(value) < 1e9:
            return str(int(value))
    return f"{value:g}"


SEED = Bound(0, 2**63 - 1, "numpy's SeedSequence takes a non-negative integer; 63 bits keep it "
             "an int64 in any metadata reader", integer=True)
SIM_CHIPS = Bound(1, 4, "the simulator's chip layouts: one centre chip, or 2 to 4 on a ring",
                  integer=True)
BATCH = Bound(1, 255, "an IMU_BATCH frame's sample count is one byte", integer=True)
SEGMENT_M = Bound(1.0, 1e6, "metres of travel per piece (a drift-rate point, a radius piece): "
                  "below 1 m (a few wheel turns) it measures wheel slip; no run is 1000 km long")
SPEED_LIMIT_MPS = Bound(0.0, 100.0, "m/s; no wheeled ground vehicle is faster")
IMU_RATE_HZ = Bound(1.0, 2000.0, "Hz: from 1 Hz (already too slow to follow a spinning wheel) to "
                    "2 kHz (beyond the output rates of MEMS wheel modules)")
RUN_SECONDS = Bound(0.01, 1e6, "seconds: at least two samples at 200 Hz; no run lasts 11 days")
TRACK_WIDTH_M = Bound(0.1, 5.0, "m between the two wheel centres: from a 10 cm robot to a 5 m "
                      "mining truck (the axle fusion's own range, `AxleConfig`)")

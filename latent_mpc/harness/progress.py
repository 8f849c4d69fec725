"""Terminal progress for long jobs: count, rate, steps/s and ETA on one line (stderr)."""

from __future__ import annotations

import sys
import time


class Progress:
    """Prints ``label done/total, items/s, steps/s, ETA`` at most every ``every_s`` seconds.

    ``done`` items (a resumed job's) count toward ``done/total`` but not toward the rate and ETA,
    which are of the items done since this object was made."""

    def __init__(self, total: int, label: str, every_s: float = 2.0, stream=None, done: int = 0):
        self.total, self.label, self.every_s = total, label, every_s
        self.stream = stream or sys.stderr
        self.done, self.steps, self._start = done, 0, done
        self.t0 = self._last = time.perf_counter()

    def update(self, n: int = 1, steps: int = 0, note: str = "") -> None:
        """Count ``n`` more items (and ``steps`` env steps); print if due or finished."""
        self.done += n
        self.steps += steps
        now = time.perf_counter()
        if now - self._last < self.every_s and self.done < self.total:
            return
        self._last = now
        el = max(now - self.t0, 1e-9)
        new = self.done - self._start
        eta = (self.total - self.done) * el / max(new, 1)
        self.stream.write(f"[{self.label}] {self.done}/{self.total}  {new / el:.2f}/s  "
                          f"{self.steps / el:.0f} steps/s  elapsed {el:.0f}s  ETA {eta:.0f}s  {note}\n")
        self.stream.flush()

"""Terminal progress for long jobs: count, rate, steps/s and ETA on one line (stderr)."""

from __future__ import annotations

import sys
import time


class Progress:
    """Prints ``label done/total, items/s, steps/s, ETA`` at most every ``every_s`` seconds."""

    def __init__(self, total: int, label: str, every_s: float = 2.0, stream=None):
        self.total, self.label, self.every_s = total, label, every_s
        self.stream = stream or sys.stderr
        self.done, self.steps = 0, 0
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
        eta = (self.total - self.done) * el / max(self.done, 1)
        self.stream.write(f"[{self.label}] {self.done}/{self.total}  {self.done / el:.2f}/s  "
                          f"{self.steps / el:.0f} steps/s  elapsed {el:.0f}s  ETA {eta:.0f}s  {note}\n")
        self.stream.flush()

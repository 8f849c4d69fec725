"""The checkpoint-selection rule, as pure functions over success rates: ``train`` applies it as the
validations arrive, ``analysis.runs`` recomputes it from a run's files (numpy-free, torch-free)."""

from __future__ import annotations

from collections.abc import Sequence


def is_finalist(rate: float, best: float, margin: float) -> bool:
    """Whether a validation at success ``rate`` joins the best one (``best``, the highest so far) in the
    end-of-run tie-break: it succeeded at all and is within ``margin`` of ``best``. Success rates are
    multiples of 1/episodes, so the 1e-9 lets no float slip past the margin."""
    return rate > 0 and rate >= best - margin - 1e-9


def tiebreak_winner(rates: Sequence[float]) -> int:
    """Index of the finalist with the highest tie-break success, the earliest of equals."""
    return max(range(len(rates)), key=lambda i: (rates[i], -i))

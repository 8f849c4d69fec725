"""A short soak (mixed methods and traffic modes in one process): no NaN, no crash, bounded growth."""

import pytest

from latent_mpc.config import Config, replace_path
from latent_mpc.harness.soak import growth, soak

#: The 1,000-episode soak (docs/benchmarks.md, benchmarks/soak.py) grew RSS by this much per episode after its
#: warm-up; the short run may grow by at most 3x that rate plus a 15 MB allowance for allocator noise.
SOAK_MB_PER_EPISODE = 0.0187


@pytest.mark.slow
def test_short_soak_has_no_nan_and_bounded_growth():
    cfg = replace_path(Config(), "env.episode.max_steps", 25)
    df = soak(cfg, 64, {}, seed=90_000)
    assert len(df) == 64 and set(df.method) == {"ours", "ours-plus", "vanilla-rl", "hard-mpc", "soft-mpc"}
    assert set(df.traffic) == {"full", "simplified"}
    assert (df.nan_columns == "").all() and not df.nan_in_summary.any()
    g = growth(df, warmup=16)
    assert g["rss_growth_mb"] <= 15.0 + 3 * SOAK_MB_PER_EPISODE * (len(df) - 16)
    assert g["fd_growth"] <= 2 and g["thread_growth"] <= 2 and g["tmp_growth"] <= 0

"""Analysis helpers for the notebooks in this folder (they read run directories only)."""

"""Methods layer: what each method adds to the shared harness, behind one interface (``registry``).

Builds on ``sim``, ``control`` and ``learning``; never imports the harness or the CLI. This package's
own ``__init__`` imports nothing, so the baselines (top-level ``baselines``, per the design card) can
use ``methods.common`` while ``methods.registry`` imports them.
"""

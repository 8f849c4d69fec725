"""Rotating checkpoints with a sha256 manifest verified before anything is loaded.

A checkpoint is a directory ``step_<n>/`` of torch files plus ``meta.json`` and ``manifest.json``
(one sha256 per file). It is written under a temporary name, flushed to disk (fsync) and renamed
when complete, so a run killed mid-write leaves no half checkpoint under a real name. torch.load
does not notice a truncated or bit-flipped file by itself: the manifest does.
"""

from __future__ import annotations

import hashlib
import json
import logging
import shutil
from pathlib import Path
from typing import Any

import torch

from latent_mpc.atomic import fsync_dir, fsync_file
from latent_mpc.faults import pause_if_asked

log = logging.getLogger(__name__)


class CheckpointError(RuntimeError):
    """No usable checkpoint; the message names the file(s) that failed."""


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def save(root: Path, step: int, parts: dict[str, Any], meta: dict[str, Any], keep: int) -> Path:
    """Write ``parts`` (name -> torch-serialisable object) and ``meta`` as checkpoint ``step``; rotate."""
    root.mkdir(parents=True, exist_ok=True)
    final = root / f"step_{step:09d}"
    tmp = root / f".tmp_step_{step:09d}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    for name, obj in parts.items():
        torch.save(obj, tmp / f"{name}.pt")
    (tmp / "meta.json").write_text(json.dumps(meta, indent=2, default=str))
    manifest = {p.name: _sha256(p) for p in sorted(tmp.iterdir())}
    (tmp / "manifest.json").write_text(json.dumps(manifest, indent=2))
    for p in tmp.iterdir():
        fsync_file(p)
    fsync_dir(tmp)
    pause_if_asked("checkpoint", root)  # fault injection: a test kills the run here
    shutil.rmtree(final, ignore_errors=True)
    tmp.rename(final)
    fsync_dir(root)
    for old in sorted(root.glob("step_*"))[:-keep]:
        shutil.rmtree(old)
    return final


def verify(ckpt: Path) -> list[str]:
    """Problems with a checkpoint directory (empty list when every file matches its manifest)."""
    man = ckpt / "manifest.json"
    if not man.exists():
        return [f"{man} is missing"]
    try:
        manifest = json.loads(man.read_text())
    except json.JSONDecodeError as exc:
        return [f"{man} is not valid JSON ({exc})"]
    problems = []
    for name, digest in manifest.items():
        path = ckpt / name
        if not path.exists():
            problems.append(f"{path} is missing")
        elif _sha256(path) != digest:
            problems.append(f"{path} does not match its sha256 in the manifest (truncated or corrupted)")
    return problems


def latest(root: Path) -> Path:
    """Newest checkpoint that verifies; older ones are tried (with a warning naming the bad file)."""
    candidates = sorted(Path(root).glob("step_*"), reverse=True)
    if not candidates:
        raise CheckpointError(f"no checkpoint under {root}")
    failures = []
    for ck in candidates:
        problems = verify(ck)
        if not problems:
            if failures:
                log.warning("skipped corrupt checkpoint(s): %s", "; ".join(failures))
            return ck
        failures.extend(problems)
    raise CheckpointError("no checkpoint under %s verifies: %s" % (root, "; ".join(failures)))


def load(ckpt: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    """(parts, meta) of a checkpoint, after verifying it."""
    problems = verify(ckpt)
    if problems:
        raise CheckpointError("; ".join(problems))
    manifest = json.loads((ckpt / "manifest.json").read_text())
    parts = {Path(n).stem: torch.load(ckpt / n, weights_only=False) for n in manifest if n.endswith(".pt")}
    return parts, json.loads((ckpt / "meta.json").read_text())

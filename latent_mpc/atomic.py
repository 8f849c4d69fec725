"""Atomic file writes: a kill at any moment leaves either the previous version of a file or the new one.

Everything is written under a temporary name in the same directory, flushed to disk (fsync), and
renamed over the final name (``os.replace`` is atomic on POSIX); the directory is fsynced so the
rename itself survives a power cut. Standard library only, so every layer may use it.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
from pathlib import Path
from typing import Iterator

from latent_mpc.faults import pause_if_asked


def fsync_dir(path: Path) -> None:
    """Flush a directory entry (a rename or a new file) to disk."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def fsync_file(path: Path) -> None:
    """Flush a written file's data to disk."""
    with open(path, "rb+") as f:
        os.fsync(f.fileno())


@contextlib.contextmanager
def replacing(path: str | Path) -> Iterator[Path]:
    """``with replacing(p) as tmp:`` write ``tmp`` (any library); on success it atomically becomes ``p``."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        yield tmp
        fsync_file(tmp)
        pause_if_asked(path.name, path.parent)
        os.replace(tmp, path)
        fsync_dir(path.parent)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_text(path: str | Path, text: str) -> None:
    """Atomically write a text file."""
    with replacing(path) as tmp:
        tmp.write_text(text)


def sha256_file(path: str | Path) -> str:
    """The sha256 of a file's bytes (hex)."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()

"""Atomic file writes: a kill at any moment leaves either the previous version of a file or the new one.

Everything is written under a temporary name in the same directory, flushed to disk (fsync), and
renamed over the final name (``os.replace`` is atomic on POSIX); the directory is fsynced so the
rename itself survives a power cut. Standard library only, so every layer may use it.
"""

from __future__ import annotations

import contextlib
import os
import time
from pathlib import Path
from typing import Iterator

#: Fault injection (tests): ``NAME@K`` makes the K-th write of a file named NAME in this process
#: pause before its rename (its data complete under the temporary name), after creating the marker
#: ``NAME.paused`` next to it, so a test can SIGKILL it inside the write.
PAUSE_ENV = "LATENT_MPC_FAULT_PAUSE_WRITE"
_writes: dict[str, int] = {}


def pause_if_asked(name: str, where: Path) -> None:
    """The fault-injection hook of :data:`PAUSE_ENV` (a no-op unless it names this write)."""
    want, _, k = os.environ.get(PAUSE_ENV, "").partition("@")
    if want != name:
        return
    _writes[name] = _writes.get(name, 0) + 1
    if _writes[name] == int(k or 1):
        (where / f"{name}.paused").write_text(str(os.getpid()))
        time.sleep(3600)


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

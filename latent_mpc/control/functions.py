"""CasADi functions called through bound numpy buffers, and solvers compiled to C with a cache.

``Function.__call__`` converts every argument to a DM and back: 25-60 us a call here, more than the
arithmetic of a model step or a 50-step roll-out. :class:`Bound` binds preallocated numpy arrays to a
``FunctionBuffer`` once (CasADi >= 3.6) and evaluates in ~0.3 us, with the same arithmetic and so the
same bits. :class:`Solver` compiles an nlpsol's functions with CasADi's shell JIT, caches the build
outside the repository and falls back to the interpreter (same results) when it cannot. Imports numpy
and casadi only.
"""

from __future__ import annotations

import fcntl
import functools
import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
import warnings
from pathlib import Path

import casadi as ca
import numpy as np


class Bound:
    """``f`` with its inputs and outputs bound to numpy arrays; every input and output must be dense.

    ``bound(a, b, ...)`` copies each argument (any shape holding the input's entries in CasADi's
    column-major order, e.g. the (r, c) matrix itself, or a scalar) into its buffer, evaluates, and
    returns the outputs as new arrays of CasADi's shapes ((r, c); a column (r, 1) as a vector (r,), a
    scalar as a float).
    """

    def __init__(self, f: ca.Function):
        self.f = f
        for kind, n, nnz, numel in (("input", f.n_in(), f.nnz_in, f.numel_in), ("output", f.n_out(), f.nnz_out,
                                                                                f.numel_out)):
            sparse = [i for i in range(n) if nnz(i) != numel(i)]
            if sparse:
                raise ValueError(f"{f.name()}: {kind}s {sparse} are sparse; Bound takes dense functions only")
        self._in = [np.zeros(f.nnz_in(i)) for i in range(f.n_in())]
        self._out = [np.zeros(f.nnz_out(i)) for i in range(f.n_out())]
        self._shapes = [(f.size1_out(i), f.size2_out(i)) for i in range(f.n_out())]
        self._buffer, self._eval = f.buffer()
        for i, a in enumerate(self._in):
            self._buffer.set_arg(i, memoryview(a))
        for i, a in enumerate(self._out):
            self._buffer.set_res(i, memoryview(a))

    def __call__(self, *args) -> tuple[np.ndarray, ...]:
        if len(args) != len(self._in):
            raise TypeError(f"{self.f.name()} takes {len(self._in)} inputs, got {len(args)}")
        for buf, value in zip(self._in, args):
            buf[:] = np.reshape(np.asarray(value, dtype=float), -1, order="F")
        self._eval()
        return tuple(float(a[0]) if s == (1, 1) else np.reshape(a, s, order="F").copy() if s[1] > 1 else a.copy()
                     for a, s in zip(self._out, self._shapes))

    def stats(self) -> dict:
        """The evaluation's statistics (a solver's ``return_status``, ``success``, ``iter_count``, ...)."""
        return self._buffer.stats()


# ---------------------------------------------------------------------------------- compiled solvers

#: Set to 1 to keep every solver interpreted whatever ``mpc.compile`` says (as NUMBA_DISABLE_JIT does for
#: numba): for test suites, and machines where a compile's CPU time matters more than solve time.
DISABLE_ENV = "LATENT_MPC_DISABLE_COMPILE"
#: Where compiled solvers are cached (default ``$XDG_CACHE_HOME/latent-mpc/casadi``, or ~/.cache/...).
CACHE_ENV = "LATENT_MPC_CACHE_DIR"
#: -O1 without -march or -ffast-math: gcc keeps the interpreter's operation order, so the compiled
#: solver computes the same bits (tested); -O2 compiles longer for no measured gain.
FLAGS = ("-O1",)
_STALE_LOCK_S = 3600.0  # a compile running longer than this is taken to be hung
_warned: set[str] = set()


def _warn_once(message: str) -> None:
    if message not in _warned:
        _warned.add(message)
        warnings.warn(message, RuntimeWarning, stacklevel=3)


def cache_dir() -> Path:
    """The compiled-solver cache: ``$LATENT_MPC_CACHE_DIR``, else ``$XDG_CACHE_HOME/latent-mpc/casadi``."""
    if os.environ.get(CACHE_ENV):
        return Path(os.environ[CACHE_ENV])
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "latent-mpc" / "casadi"


@functools.lru_cache(maxsize=None)
def _compiler_version(cc: str) -> str:
    """The first line of ``cc --version`` (asked once per process, not at every MPC build)."""
    return (subprocess.run([cc, "--version"], capture_output=True, text=True).stdout.splitlines() or [""])[0]


def compiler() -> str | None:
    """The C compiler CasADi's shell JIT would call (``cc``/``gcc`` on PATH), or None."""
    return shutil.which("gcc") or shutil.which("cc")


class Solver:
    """An nlpsol built from its SX oracle: interpreted at once, and compiled to C when ``mode`` asks.

    ``mode``: ``"off"`` (interpreted only), ``"wait"`` (compile now unless cached: the first build of a
    problem takes a C compile of 2-150 s, the next load ~20 ms), ``"background"`` (start the compile in
    a detached process and keep solving interpreted; :meth:`refresh` swaps the compiled solver in once its
    cache file exists). The cache key is the sha256 of the serialized oracle, plugin, options, CasADi
    version, compiler and flags. No compiler, a failed compile or a corrupt cache file: a warning once,
    and the interpreted solver (same results) solves on.
    """

    def __init__(self, name: str, plugin: str, oracle: ca.Function, opts: dict, mode: str = "background",
                 interpreted: ca.Function | None = None):
        if mode not in ("off", "wait", "background"):
            raise ValueError(f"compile mode must be 'off', 'wait' or 'background', got {mode!r}")
        self.name, self.plugin, self.oracle, self.opts = name, plugin, oracle, dict(opts)
        self._interpreted = interpreted  # built on first use: a cached compiled solver does without it
        self.compiled: ca.Function | None = None
        self.mode = "off" if os.environ.get(DISABLE_ENV) == "1" else mode
        cc = compiler() if self.mode != "off" else None
        if self.mode != "off" and cc is None:
            _warn_once("no C compiler (gcc/cc) on PATH: MPC solvers stay interpreted (same results, slower)")
            self.mode = "off"
        if self.mode == "off":
            return
        self.cc = cc
        self.path = cache_dir() / f"{self.key(cc)}.casadi"
        if not self.refresh():
            self._compile(wait=self.mode == "wait")
            self.refresh()

    @property
    def interpreted(self) -> ca.Function:
        """The solver on CasADi's interpreter (what an export saves)."""
        if self._interpreted is None:
            self._interpreted = ca.nlpsol(self.name, self.plugin, self.oracle, self.opts)
        return self._interpreted

    @property
    def current(self) -> ca.Function:
        """The compiled solver when there is one, else the interpreted one."""
        return self.compiled if self.compiled is not None else self.interpreted

    def key(self, cc: str) -> str:
        """sha256 over everything that defines the compiled solver."""
        parts = [self.oracle.serialize(), self.plugin, json.dumps(self.opts, sort_keys=True), ca.__version__,
                 cc, _compiler_version(cc), *FLAGS]
        return hashlib.sha256("\n".join(parts).encode()).hexdigest()

    def refresh(self) -> bool:
        """Load the compiled solver if its cache file exists now; whether one is in use."""
        if self.compiled is not None or self.mode == "off" or not self.path.exists():
            return self.compiled is not None
        try:
            f = _load(self.path)
            if (f.size1_in(0), f.size1_in(1)) != (self.oracle.size1_in(0), self.oracle.size1_in(1)):
                raise ValueError("its sizes are another problem's")
        except Exception as exc:  # a truncated or foreign file: drop it, solve interpreted
            _warn_once(f"compiled solver {self.path} unusable ({exc}); removed, solving interpreted")
            self.path.unlink(missing_ok=True)
            self.mode = "off"
            return False
        self.compiled = f
        return True

    def _compile(self, wait: bool) -> None:
        """Compile into the cache in a child process, one per key: a lock file holding the child's pid keeps
        the others out (a lock whose process is gone is taken over); a compile that failed leaves a
        ``.failed`` file, and the problem then stays interpreted on this machine (delete it to retry)."""
        root = self.path.parent
        root.mkdir(parents=True, exist_ok=True)
        lock, failed = self.path.with_suffix(".lock"), self.path.with_suffix(".failed")
        if failed.exists():
            _warn_once(f"compiling {self.name} failed before ({failed}): solving interpreted")
            return
        try:
            os.close(os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
        except FileExistsError:
            if _lock_alive(lock):
                while wait and lock.exists() and not self.path.exists():
                    time.sleep(0.5)
                return
            lock.write_text("")  # a dead compile's lock: take it over
        job = self.path.with_suffix(".job.json")
        self.oracle.save(str(self.path.with_suffix(".oracle")))
        job.write_text(json.dumps({"name": self.name, "plugin": self.plugin, "opts": self.opts,
                                   "oracle": str(self.path.with_suffix(".oracle")), "out": str(self.path),
                                   "lock": str(lock), "failed": str(failed), "compiler": self.cc}))
        with open(self.path.with_suffix(".log"), "w") as log:
            code = f"from latent_mpc.control.functions import compile_job; compile_job({str(job)!r})"
            proc = subprocess.Popen([sys.executable, "-c", code], cwd=root, stdout=log, stderr=subprocess.STDOUT,
                                    start_new_session=True)
        lock.write_text(str(proc.pid))
        if not wait:
            threading.Thread(target=proc.wait, daemon=True).start()  # reaped when it ends, not left a zombie
        elif proc.wait() != 0:
            _warn_once(f"compiling {self.name} failed (see {self.path.with_suffix('.log')}): solving interpreted")


def _load(path: Path) -> ca.Function:
    """Load a compiled solver from the cache.

    Its shared library is written out from the file on a process's first load (when absent) and then
    dlopened; one lock per file keeps a second process from truncating the library another is mapping.
    Each loaded function holds an empty ``jit_tmp*.c`` in CasADi's temporary work directory until it is
    destroyed, so a process that exits without destructors (a pool worker) leaves it behind: the work
    directory is the cache's ``tmp/``, never the caller's working directory, and files older than a day
    are swept there.
    """
    tmp = path.parent / "tmp"
    tmp.mkdir(parents=True, exist_ok=True)
    ca.GlobalOptions.setTempWorkDir(str(tmp) + os.sep)
    for old in tmp.glob("jit_tmp*.c"):
        try:
            if time.time() - old.stat().st_mtime > 86400.0:
                old.unlink()
        except FileNotFoundError:
            pass
    with open(path.with_suffix(".load-lock"), "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            return ca.Function.load(str(path))
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


def _lock_alive(lock: Path) -> bool:
    """Whether a compile lock belongs to a running compile: its pid is alive (an empty lock, the parent
    between creating it and starting the child, counts for a minute)."""
    try:
        text, age = lock.read_text().strip(), time.time() - lock.stat().st_mtime
    except FileNotFoundError:
        return False
    if not text:
        return age < 60.0
    try:
        os.kill(int(text), 0)
    except (ProcessLookupError, ValueError):
        return False
    except PermissionError:  # alive, another user's
        return True
    return age < _STALE_LOCK_S


def compile_job(job_file: str) -> None:
    """The child of :meth:`Solver._compile`: build the jitted solver (in a scratch directory, where CasADi's
    shell compiler leaves its files) and write it to the cache atomically."""
    job = json.loads(Path(job_file).read_text())
    scratch = tempfile.TemporaryDirectory(prefix="latent-mpc-jit-")
    os.chdir(scratch.name)
    try:
        opts = dict(job["opts"], jit=True, compiler="shell", jit_serialize="embed",
                    jit_options={"compiler": job["compiler"], "flags": list(FLAGS), "verbose": False})
        solver = ca.nlpsol(job["name"], job["plugin"], ca.Function.load(job["oracle"]), opts)
        tmp = job["out"] + f".{os.getpid()}.tmp"
        solver.save(tmp)
        os.replace(tmp, job["out"])
        del solver  # its destructor removes CasADi's files before the scratch directory goes
    except Exception as exc:
        Path(job["failed"]).write_text(f"{type(exc).__name__}: {exc}\n")
        raise
    finally:
        for f in (job["lock"], job["oracle"], job_file):
            Path(f).unlink(missing_ok=True)
        scratch.cleanup()

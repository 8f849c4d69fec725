"""Run directories that describe themselves: resolved config, seed, git revision, package versions, machine."""

from __future__ import annotations

import json
import platform
import subprocess
import sys
import time
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from latent_mpc.atomic import sha256_file, write_text
from latent_mpc.config import Config, config_from_dict, to_dict

REPO = Path(__file__).resolve().parents[2]
RUNS = REPO / "runs"
PACKAGES = ("latent-mpc", "libsumo", "eclipse-sumo", "sumolib", "casadi", "torch", "torchrl", "tensordict",
            "gymnasium", "numpy", "pandas", "pyarrow", "matplotlib", "ray")


def git_revision() -> str:
    """HEAD's commit, with '-dirty' when the work tree has uncommitted changes; 'unknown' outside git."""
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO, capture_output=True, text=True, check=True)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=REPO,
                               capture_output=True, text=True, check=True)
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return rev.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")


def package_versions() -> dict[str, str]:
    """Installed versions of the packages that decide a result."""
    out = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def machine() -> str:
    """The CPU model and the SIMD levels numpy dispatches to: results are reproducible per such kind of machine
    (two EPYCs, with and without AVX-512, give the same episodes different last bits, which closed loops through
    an optimiser or a learner amplify), so every run records it."""
    from numpy._core._multiarray_umath import __cpu_features__

    info = Path("/proc/cpuinfo")
    cpu = next((line.split(":", 1)[1].strip() for line in info.read_text().splitlines()
                if line.startswith("model name")), "") if info.exists() else ""
    levels = [k for k in ("X86_V2", "X86_V3", "X86_V4", "AVX512_SKX", "ASIMD", "SVE") if __cpu_features__.get(k)]
    simd = ", ".join(levels) or "baseline"
    return f"{cpu or platform.processor() or platform.machine()}; numpy {np.__version__} SIMD {simd}"


def new_run_dir(kind: str, seed: int, out: str | Path | None = None) -> Path:
    """``out`` if given, else ``runs/<kind>-<UTC time>-s<seed>``; created, must not hold a previous run."""
    path = Path(out) if out else RUNS / f"{kind}-{time.strftime('%Y%m%d-%H%M%S', time.gmtime())}-s{seed}"
    if (path / "run.json").exists():
        raise FileExistsError(f"{path} already holds a run (run.json); choose another --out or use --resume")
    path.mkdir(parents=True, exist_ok=True)
    return path


def write_run_info(path: Path, cfg: Any, seed: int, extra: dict[str, Any] | None = None) -> None:
    """config.json (the resolved config) and run.json (seed, command, revision, versions, machine, time)."""
    write_text(path / "config.json", json.dumps(to_dict(cfg), indent=2, default=str))
    info = {"seed": seed, "command": sys.argv, "git_revision": git_revision(), "packages": package_versions(),
            "platform": platform.platform(), "machine": machine(),
            "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    info.update(extra or {})
    write_text(path / "run.json", json.dumps(info, indent=2, default=str))


def record_inputs(run: Path, files: list[Path], key: str) -> None:
    """Add the sha256 of each file a run read (a policy, a checkpoint's files) to its run.json under ``key``."""
    info = json.loads((run / "run.json").read_text())
    info.setdefault(key, {}).update({str(f): sha256_file(f) for f in files})
    write_text(run / "run.json", json.dumps(info, indent=2, default=str))


class RunDirError(RuntimeError):
    """A run directory that cannot be continued or read; the message names the file."""


def stored_config(run: Path) -> Config:
    """The Config a run directory was made with (its config.json); unknown or invalid keys are a ConfigError."""
    try:
        tree = json.loads((Path(run) / "config.json").read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise RunDirError(f"{Path(run) / 'config.json'} is missing or unreadable: {exc}") from exc
    return config_from_dict(tree)

"""What machine a figure was measured on: CPU, cores, RAM, versions and the git commit."""

from __future__ import annotations

import os
import platform
import subprocess
import sys
from collections.abc import Mapping
from importlib import metadata
from pathlib import Path
from typing import Any

_VERSIONED_PACKAGES = ("numpy", "torch", "torchvision", "mujoco", "gymnasium", "scipy")


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _ram_gib() -> float | None:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                return int(line.split()[1]) / 2**20  # kB -> GiB
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30
    except (ValueError, OSError, AttributeError):
        return None


def _package_version(name: str) -> str | None:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def git_commit(repo: str | os.PathLike | None = None) -> dict[str, Any]:
    """``{"commit": sha or None, "dirty": bool or None}`` of the checkout holding this file."""
    where = Path(repo) if repo is not None else Path(__file__).resolve().parent
    try:
        sha = subprocess.run(
            ["git", "-C", str(where), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout.strip()
        status = subprocess.run(
            ["git", "-C", str(where), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None}
    return {"commit": sha, "dirty": bool(status.strip())}


def machine_info() -> dict[str, Any]:
    """CPU, cores, RAM, OS, Python, key package versions, GPU and git commit of this run."""
    usable: int | None
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count()
    info: dict[str, Any] = {
        "cpu": _cpu_model(),
        "cpu_count": os.cpu_count(),
        "cpu_usable": usable,
        "ram_gib": _ram_gib(),
        "os": platform.platform(),
        "python": sys.version.split()[0],
        "versions": {name: _package_version(name) for name in _VERSIONED_PACKAGES},
        "mujoco_gl": os.environ.get("MUJOCO_GL"),
        "gpu": None,
    }
    info["versions"]["masslift"] = _package_version("masslift")
    torch = sys.modules.get("torch")
    if torch is not None:
        # Only when the benchmark already uses torch: importing it here would cost seconds.
        info["torch_threads"] = torch.get_num_threads()
        if torch.cuda.is_available():
            info["gpu"] = torch.cuda.get_device_name(0)
    info.update(git_commit())
    return info


def machine_line(info: Mapping[str, Any]) -> str:
    """One human line: ``AMD EPYC, 2 cores, 24 GiB, Linux-..., torch 2.14.1, mujoco 4.0.1``."""
    v = info.get("versions", {})
    ram = info.get("ram_gib")
    parts = [
        str(info.get("cpu")),
        f"{info.get('cpu_usable')} cores",
        f"{ram:.0f} GiB" if isinstance(ram, int | float) else "RAM unknown",
        str(info.get("gpu") or "no GPU"),
        str(info.get("os")),
        f"Python {info.get('python')}",
        f"torch {v.get('torch')}",
        f"mujoco {v.get('mujoco')}",
        f"numpy {v.get('numpy')}",
    ]
    commit = info.get("commit")
    if commit:
        parts.append(f"commit {commit[:10]}{' (dirty)' if info.get('dirty') else ''}")
    return ", ".join(parts)

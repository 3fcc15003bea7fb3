"""What produced a figure: the weights' hash, the code's commit, the machine."""

from __future__ import annotations

import hashlib
import os
import platform
import subprocess
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with Path(path).open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def git_commit() -> str:
    """The checkout's commit, with "+dirty" when tracked files differ from it; "unknown" outside git."""
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO, capture_output=True, text=True,
                                check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=REPO,
                               capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return commit + ("+dirty" if dirty else "")


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def checkout_path(path: Path) -> str:
    """`path` relative to the checkout when it lies inside it (a bench run from a temporary worktree names
    the file as the repository does, not as /tmp/...), else as given."""
    try:
        return str(Path(path).resolve().relative_to(REPO))
    except ValueError:
        return str(path)


def provenance(checkpoint: Path | None = None, **config) -> dict:
    """A record for a result file: commit, machine, the checkpoint (its path in the checkout) and its sha256,
    and `config` as given."""
    record = dict(commit=git_commit(), machine=dict(platform=platform.platform(), cpu=cpu_model(), cpus=os.cpu_count()),
                  config=config)
    if checkpoint is not None:
        record["checkpoint"] = dict(path=checkout_path(checkpoint), sha256=file_sha256(checkpoint))
    return record

"""A run file's provenance: the drogue version, the command line, the input files' hashes, the git commit."""

from __future__ import annotations

import datetime as dt
import functools
import hashlib
import json
import os
import shlex
import subprocess
import sys
from collections.abc import Iterable
from pathlib import Path

from drogue import __version__


def sha256_file(path: str | os.PathLike, chunk_bytes: int = 1 << 20) -> str:
    """SHA-256 of a file, hex.

    Remembered for the file as it is (its device, inode, size and modification time): a film of 20,000 frames
    (2 GB) takes seconds to hash, and a correction by hand asks twice (is this the run's film; the new run's
    provenance)."""
    stat = os.stat(path)
    return _sha256(os.fspath(path), stat.st_dev, stat.st_ino, stat.st_size, stat.st_mtime_ns, chunk_bytes)


@functools.lru_cache(maxsize=64)
def _sha256(path: str, device: int, inode: int, size: int, mtime_ns: int, chunk_bytes: int) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk_bytes):
            digest.update(block)
    return digest.hexdigest()


def git_commit() -> str:
    """The git commit of drogue's own source tree, or "" outside a checkout."""
    try:
        out = subprocess.run(
            ["git", "-C", str(Path(__file__).resolve().parent), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return ""
    return out.stdout.strip() if out.returncode == 0 else ""


def provenance(inputs: Iterable[str | os.PathLike] = (), argv: list[str] | None = None) -> dict[str, str]:
    """The provenance metadata record: version, command line, input hashes, git commit."""

    hashes = {str(p): sha256_file(p) for p in inputs}
    return {
        "drogue_version": __version__,
        "python": sys.version.split()[0],
        "command_line": shlex.join(sys.argv if argv is None else argv),
        "input_sha256": json.dumps(hashes, sort_keys=True),
        "git_commit": git_commit(),
        "created_utc": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
    }

"""The README's install step (scripts/install.sh): drogue's own environment, whatever Python the machine has.

Run against stand-ins on a PATH of their own (a `python3` that says which version it is and whether its venv
module works, an `id` that says who runs it), so that each case holds on any machine; the whole install on a
system Python is what the README's commands do (CI runs them from a fresh clone).
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _setup(tmp_path: Path, version: str, venv_works: bool, uid: int) -> tuple[Path, dict]:
    repo = tmp_path / "repo"
    (repo / "scripts").mkdir(parents=True)
    shutil.copy(ROOT / "scripts" / "install.sh", repo / "scripts" / "install.sh")
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    for tool in ("dirname", "mkdir", "rm"):
        (bin_dir / tool).symlink_to(shutil.which(tool))
    major, minor = (int(x) for x in version.split(".")[:2])
    venv = "mkdir -p .venv/bin; exit 0" if venv_works else "echo 'ensurepip is not available' >&2; exit 1"
    stand_ins = {
        "python3": f"""case "$*" in
  --version) echo "Python {version}" ;;
  "-c import sys; sys.exit(sys.version_info < (3, 11))") exit {int((major, minor) < (3, 11))} ;;
  -c*) echo "{major}.{minor}" ;;
  "-m venv .venv") {venv} ;;
esac""",
        "id": f"echo {uid}",
    }
    for name, body in stand_ins.items():
        (bin_dir / name).write_text("#!/bin/sh\n" + body + "\n")
        (bin_dir / name).chmod(0o755)
    return repo, {"PATH": str(bin_dir), "HOME": str(repo)}


def _install(repo: Path, env: dict) -> subprocess.CompletedProcess:
    return subprocess.run(["/bin/bash", "scripts/install.sh"], cwd=repo, env=env, capture_output=True, text=True, timeout=60)


def test_a_python_older_than_3_11_is_refused_in_one_line_naming_what_was_found(tmp_path):
    repo, env = _setup(tmp_path, "3.10.12", venv_works=True, uid=1000)
    result = _install(repo, env)
    assert result.returncode == 1 and not (repo / ".venv").exists()
    (line,) = result.stderr.strip().splitlines()
    assert "drogue needs Python 3.11 or newer (found: Python 3.10.12)" in line and "PYTHON=/path/to/python3.11" in line


def test_a_python_without_its_venv_module_says_what_to_install(tmp_path):
    """Debian's system Python without python3-venv, run by a user who is not root and has no sudo: one line naming
    the packages, and no half-made environment left."""
    repo, env = _setup(tmp_path, "3.11.2", venv_works=False, uid=1000)
    result = _install(repo, env)
    assert result.returncode == 1 and not (repo / ".venv").exists()
    (line,) = result.stderr.strip().splitlines()
    assert line == "scripts/install.sh: python3 has no working venv module: install python3-venv python3.11-venv (Debian/Ubuntu) and run again"

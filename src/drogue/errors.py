"""The one exception type the command line turns into a one-line message.

Every error a user can cause (a bad file, a bad field, a bad frame) is raised as a
:class:`DrogueError` whose message names the file, field or frame. The CLI prints
it on one line and exits non-zero; anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any


class DrogueError(Exception):
    """A user-facing error: the message names the file, field or frame at fault."""


class PartialRunError(DrogueError):
    """A run that failed part way: what it had computed is kept in a partial file, ``kept``
    (beside the earlier output, which it never replaces)."""

    def __init__(self, message: str, kept: os.PathLike | str) -> None:
        super().__init__(message)
        self.kept = Path(kept)


class RunInterrupted(KeyboardInterrupt):
    """Ctrl-C (or SIGTERM) during a run that kept what it had computed in ``kept``."""

    def __init__(self, message: str, kept: os.PathLike | str) -> None:
        super().__init__(message)
        self.kept = Path(kept)


class StageOrderError(DrogueError, TypeError):
    """A stage was given the output of the wrong stage; the message says what to call first."""


def validation_message(path: object, error: Any) -> str:
    """One line for the first problem pydantic found in a file: ``<file>: field '<a.b>': <what>``."""
    first = error.errors()[0]
    field = ".".join(str(part) for part in first["loc"]) or "(top level)"
    return f"{path}: field '{field}': {first['msg'].removeprefix('Value error, ')}"


def read_yaml_mapping(path: str | os.PathLike, kind: str, form: str) -> dict:
    """A YAML file's mapping, or one line naming the file: missing, not YAML, or not a mapping.

    ``kind`` names the file in messages ("vehicle file"); ``form`` says what it should be
    ("a YAML mapping with 'format: drogue.vehicle/1'").
    """
    import yaml  # PyYAML at first use: not in every command's start

    path = Path(path)
    try:
        raw = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise DrogueError(f"{path}: {kind} not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise DrogueError(f"{path}: cannot read {kind}: {exc}") from None
    except yaml.YAMLError as exc:
        where = getattr(exc, "problem_mark", None)
        line = f" (line {where.line + 1})" if where is not None else ""
        raise DrogueError(f"{path}: not valid YAML{line}") from None
    if not isinstance(raw, dict):
        raise DrogueError(f"{path}: a {kind} is {form}")
    return raw

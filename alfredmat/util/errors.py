"""The one error type for a file that exists but cannot be read as what it should be (torn, truncated,
random bytes, another format). The command line prints it as one line `Error: PATH: reason` (exit 2)."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path
from typing import Any


class UnreadableFileError(ValueError):
    """A damaged or foreign input file; the message starts with its path. A ValueError, so that every
    command's existing `except ValueError` reports it as bad input."""

    def __init__(self, path: str | Path, reason: str) -> None:
        self.path = str(path)
        self.reason = reason
        super().__init__(f"{path}: {reason}")


def read_toml(path: str | Path) -> dict[str, Any]:
    """A TOML file as a dict; UnreadableFileError naming the file when it is not TOML (or not text)."""
    path = Path(path)
    try:
        return tomllib.loads(path.read_bytes().decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise UnreadableFileError(path, f"not a valid TOML file ({e})") from None


def read_json(path: str | Path, hint: str = "") -> dict[str, Any]:
    """A JSON object file as a dict; UnreadableFileError naming the file when it is not one (torn by a crash,
    truncated, another format), `hint` (what to do about it) ending the message. The run files' readers are
    built on it, so that every damaged run file reads as the same one-line error; a missing file is an OSError."""
    path = Path(path)
    try:
        data = json.loads(path.read_bytes().decode("utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise UnreadableFileError(path, f"not a valid JSON file ({e})" + (f"; {hint}" if hint else "")) from None
    if not isinstance(data, dict):
        raise UnreadableFileError(path, f"not a JSON object (a {type(data).__name__})" + (f"; {hint}" if hint else ""))
    return data

"""How the command line ends on an error: one line `Error: ...` on stderr and one exit code per kind of
error, whatever the command (shared by alfredmat/cli.py and alfredmat/cli_bench.py)."""

from __future__ import annotations

import errno
import sys
from pathlib import Path
from typing import Any, NoReturn

import typer
from typer._click import exceptions as click_errors  # typer's own copy of click (typer >= 0.20)
from typer.core import TyperGroup

from alfredmat.util.errors import UnreadableFileError
from alfredmat.util.lock import LockedError

# Exit codes, the same in every command: 0 done; USAGE (2, click's own code for a bad option) when the
# command cannot start: a bad option or combination, a missing or unusable input path (ALFRED root,
# shards, run, checkpoint, spec), an output directory holding another run; FAILED (1) when the job ran
# and did not succeed: rejected trajectories under --strict, failed grid cells, a refused submission, a
# GPU check without CUDA or with failed checks.
USAGE = 2
FAILED = 1


def fail(message: str, code: int = USAGE) -> NoReturn:
    """Print a one-line error and exit: bad options and bad input never show a traceback."""
    typer.echo(f"Error: {message}", err=True)
    raise typer.Exit(code)


def os_error_line(e: OSError) -> str:
    """An OSError as the user's problem: the path and what the system said ('is a file' where a
    directory was wanted)."""
    name = e.filename if e.filename is not None else ""
    if e.errno in (errno.EEXIST, errno.ENOTDIR) and name:
        p = Path(name)
        for cand in (p, *p.parents):
            if cand.is_file():
                return f"{cand} is a file, not a directory (choose another --out)"
    return f"{name}: {e.strerror or e}" if name else str(e)


class OneLineErrors(TyperGroup):
    """Every error a user can cause ends as one line `Error: ...` on stderr, whatever the command: click's
    usage errors (exit 2; not rich's boxed panel), a damaged input file (`UnreadableFileError`), an output
    directory another process holds (`LockedError`), a file system refusing a write (exit 2)."""

    def main(self, args: Any = None, prog_name: str | None = None, complete_var: str | None = None,
             standalone_mode: bool = True, **extra: Any) -> Any:
        if not standalone_mode:
            return super().main(args, prog_name, complete_var, standalone_mode, **extra)
        try:
            rv = super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        except click_errors.NoArgsIsHelpError as e:
            e.show()  # the help text
            sys.exit(e.exit_code)
        except click_errors.ClickException as e:
            ctx = getattr(e, "ctx", None)
            hint = f" (see '{ctx.command_path} --help')" if isinstance(e, click_errors.UsageError) and ctx else ""
            typer.echo(f"Error: {e.format_message()}{hint}", err=True)
            sys.exit(e.exit_code)
        except typer.Abort:
            typer.echo("Error: aborted", err=True)
            sys.exit(FAILED)
        except (UnreadableFileError, LockedError) as e:
            typer.echo(f"Error: {e}", err=True)
            sys.exit(USAGE)
        except OSError as e:
            typer.echo(f"Error: {os_error_line(e)}", err=True)
            sys.exit(USAGE)
        sys.exit(rv if isinstance(rv, int) else 0)

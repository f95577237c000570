"""The command line's errors, exit codes and how its messages name it."""

from __future__ import annotations

from dataclasses import dataclass

EXIT_BAD_INPUT = 2
EXIT_FAILED = 1


class CliError(Exception):
    """Bad input: printed as one line, exit 2."""


@dataclass
class Names:
    """prog: how messages name the command line ("bake.py" from a checkout, "ridealong" as
    Blender's command); script: the checkout's script that runs it (scripts/bake.py sets it),
    None when it runs from the installed extension."""

    prog: str = "bake.py"
    script: str | None = None


NAMES = Names()

"""``python -m coupling_studies compare ...``: the studies' commands without the hopperfem entry point."""

from __future__ import annotations

import sys

from hopperfem.cli import run_commands

COMMANDS = {
    "compare": "coupling_studies.commands.compare",
    "sweep": "coupling_studies.commands.sweep",
}


def main(argv: list[str] | None = None) -> int:
    return run_commands(argv, prog="python -m coupling_studies", commands=COMMANDS,
                        description="DEM/continuum coupling studies")


if __name__ == "__main__":
    sys.exit(main())

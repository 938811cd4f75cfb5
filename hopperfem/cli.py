"""The ``hopperfem`` command line: one subcommand per job, each in ``hopperfem/commands``.

Every command module exposes ``HELP`` (one line), ``add_arguments(parser)`` and
``run(args) -> int``. Command modules import only the standard library at module level, so
``hopperfem --help`` is instant; the heavy imports happen inside ``run``.
"""

from __future__ import annotations

import argparse
import importlib
import sys

COMMANDS = {
    "mesh": "hopperfem.commands.mesh",
    "solve": "hopperfem.commands.solve",
    "fill": "hopperfem.commands.fill",
    "discharge": "hopperfem.commands.discharge",
    "compare": "coupling_studies.commands.compare",
    "sweep": "coupling_studies.commands.sweep",
    "export-liggghts": "hopperfem.commands.export_liggghts",
    "import-liggghts": "hopperfem.commands.import_liggghts",
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="hopperfem",
        description="Granular hopper flow: continuum FEM solver, DEM reference and their comparison.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, module_name in COMMANDS.items():
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name and module_name.startswith(exc.name):
                continue  # that command has not landed yet
            raise
        p = sub.add_parser(name, help=module.HELP, description=module.HELP)
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "_run", None):
        parser.print_help()
        return 2
    try:
        return int(args._run(args) or 0)
    except ValueError as exc:  # validated bad input: a clear message, no traceback
        print(f"hopperfem {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())

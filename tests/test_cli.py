"""The command-line dispatcher: bad input and missing packages give one line, bugs a traceback."""

import sys
import textwrap

import pytest

from hopperfem.cli import run_commands


@pytest.fixture
def command_module(tmp_path, monkeypatch):
    """A command module whose ``run`` imports the module named by ``--module``."""
    (tmp_path / "fake_command.py").write_text(textwrap.dedent("""
        import argparse, importlib
        HELP = "imports a module"
        def add_arguments(parser):
            parser.add_argument("--module")
            parser.add_argument("--bad", action="store_true")
        def run(args):
            if args.bad:
                raise ValueError("bad = True must be False")
            importlib.import_module(args.module)
            return 0
    """))
    monkeypatch.syspath_prepend(str(tmp_path))
    yield {"go": "fake_command"}
    sys.modules.pop("fake_command", None)


def test_missing_third_party_package_names_it(command_module, capsys):
    rc = run_commands(["go", "--module", "surely_not_installed_pkg.sub"], prog="p",
                      commands=command_module)
    assert rc == 2
    err = capsys.readouterr().err
    assert "'surely_not_installed_pkg'" in err and "not installed" in err


def test_missing_project_module_is_not_hidden(command_module):
    with pytest.raises(ModuleNotFoundError, match="hopperfem.no_such_module"):
        run_commands(["go", "--module", "hopperfem.no_such_module"], prog="p",
                     commands=command_module)


def test_value_error_is_one_line(command_module, capsys):
    assert run_commands(["go", "--bad"], prog="p", commands=command_module) == 2
    assert "p go: error: bad = True must be False" in capsys.readouterr().err


def test_every_command_module_imports():
    """A broken command module fails the parser instead of silently dropping the command."""
    from hopperfem.cli import COMMANDS, build_parser

    usage = build_parser().format_help()
    assert all(name in usage for name in COMMANDS)


def test_coupling_studies_main_lists_compare_and_sweep(capsys):
    from coupling_studies.__main__ import main

    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    assert "compare" in out and "sweep" in out

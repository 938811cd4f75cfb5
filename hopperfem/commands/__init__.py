"""Subcommands of the ``hopperfem`` command line (see hopperfem/cli.py for the contract)."""


def add_case_argument(parser, optional: bool = True) -> None:
    """The positional ``case`` argument every case-reading subcommand takes: a standard case
    name (`hopperfem.cases.STANDARD_NAMES`, or an alias such as ``default``) or a TOML file;
    ``optional``: may be left out (then ``default``, `hopperfem.cases.DEFAULT_CASE`)."""
    from hopperfem.cases import DEFAULT_CASE, STANDARD_NAMES

    names = ", ".join(STANDARD_NAMES)
    if optional:
        parser.add_argument("case", nargs="?", default="default",
                            help=f"standard case ({names}; default = {DEFAULT_CASE}) or a .toml file")
    else:
        parser.add_argument("case", help=f"standard case ({names}) or a .toml file")

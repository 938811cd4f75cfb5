"""``hopperfem import-liggghts``: see :mod:`hopperfem.commands.liggghts`."""

from hopperfem.commands.liggghts import IMPORT_HELP as HELP  # noqa: F401
from hopperfem.commands.liggghts import add_import_arguments as add_arguments  # noqa: F401
from hopperfem.commands.liggghts import run_import as run  # noqa: F401

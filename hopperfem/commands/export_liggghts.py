"""``hopperfem export-liggghts``: see :mod:`hopperfem.commands.liggghts`."""

from hopperfem.commands.liggghts import EXPORT_HELP as HELP  # noqa: F401
from hopperfem.commands.liggghts import add_export_arguments as add_arguments  # noqa: F401
from hopperfem.commands.liggghts import run_export as run  # noqa: F401

"""The `allocator` command line. Thin: it parses, calls the library, prints.

- `main`: `main` and `build_parser`, every subcommand's arguments, errors as one line;
- `args`: number types with their caps (`SIZE_CAPS`), `load` (the scenario of a
  command, ``--set`` applied), the checks made before any work;
- `commands`: the subcommands (`cmd_*`), each a call of the library and its printing;
- `tables`: the study summary and the task header as aligned text.

May import everything: it is the top layer. Nothing heavy is imported before a command
needs it (``allocator --help`` answers at once).
"""

from .args import load
from .main import build_parser, main
from .tables import summary_table, task_header

__all__ = ["build_parser", "load", "main", "summary_table", "task_header"]

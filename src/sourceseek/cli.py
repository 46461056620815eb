"""The ``sourceseek`` command line. Thin: each command parses options and calls the library.

Each command imports its implementation lazily so that ``sourceseek --help`` is fast and
commands that need only the runtime install never import torch.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import List, Optional

import typer

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="Perception-in-the-loop source seeking with a hybrid extremum-seeking controller.")


def _fail(exc: Exception) -> None:
    from rich.console import Console

    Console(stderr=True).print(f"[bold red]error:[/] {exc}")
    raise typer.Exit(code=2)


# ---- commands are registered below by section; keep each one thin ----

# <<< control commands (simulate) >>>
# <<< end control >>>

# <<< world commands (dataset, backgrounds) >>>
# <<< end world >>>

# <<< perception commands (train, evaluate, export) >>>
# <<< end perception >>>

# <<< closedloop commands (run, reproduce) >>>
# <<< end closedloop >>>


def main() -> None:  # console-script entry point
    app()


if __name__ == "__main__":
    sys.exit(main())

"""The ``factorasm`` command line: ``factorasm SUBCOMMAND --help`` documents each one.

Each command group declares its subcommands (``add_commands``); each handler parses its
arguments, calls one documented library function and prints what it returns. Results go to
stdout, progress and errors to stderr; a library error (:class:`FactorasmError`) prints one line
and exits with status 2, as argparse does for a bad argument.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from pathlib import Path

from factorasm import __version__
from factorasm.cli import (
    assembly_commands,
    bench,
    crossval_commands,
    data_commands,
    image_commands,
    imu_commands,
    options,
    pipeline_commands,
    segment_commands,
)
from factorasm.errors import FactorasmError

GROUPS = (assembly_commands, data_commands, crossval_commands, pipeline_commands, segment_commands, imu_commands,
          image_commands, bench)
"""The command groups, in the order ``factorasm --help`` lists their commands."""


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand."""
    parser = argparse.ArgumentParser(prog="factorasm", description="Fine-grained assembly action recognition as one "
                                     "probabilistic model. `factorasm COMMAND --help` documents each command.")
    parser.add_argument("--version", action="version", version=f"factorasm {__version__}")
    commands = parser.add_subparsers(dest="command", required=True)
    for group in GROUPS:
        group.add_commands(commands)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point (``factorasm``, ``python -m factorasm``); a library error prints one line to
    stderr and exits with status 2."""
    args = options.resolve_defaults(build_parser().parse_args(argv))
    try:
        if isinstance(getattr(args, "model", None), Path):
            from factorasm.assembly.modelfile import resolve_model_path

            args.model = resolve_model_path(args.model)
        if getattr(args, "plugin", None):
            load_plugins(args.plugin)
        return args.run(args)
    except FactorasmError as error:
        print(f"factorasm: error: {error}", file=sys.stderr)
        return 2


def load_plugins(plugins: Sequence[str]) -> None:
    """Import each ``--plugin`` (:func:`~factorasm.factors.plugins.load_plugin`), a module name
    found in the current folder too: ``python -m factorasm`` puts the current folder first on
    ``sys.path`` and the ``factorasm`` script does not, so the command puts it there for both."""
    from factorasm.factors.plugins import load_plugin

    here = os.getcwd()
    if here not in sys.path and "" not in sys.path:
        sys.path.insert(0, here)
    for plugin in plugins:
        load_plugin(plugin)

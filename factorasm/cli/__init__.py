"""The ``factorasm`` command line: ``factorasm SUBCOMMAND --help`` documents each one."""

from factorasm.cli.main import build_parser, main

__all__ = ["build_parser", "main"]

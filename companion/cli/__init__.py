"""``companion`` command line: the dispatcher (``main``) and one module per sub-command."""

from companion.cli.main import SUBCOMMANDS, build_parser, main

__all__ = ["SUBCOMMANDS", "build_parser", "main"]

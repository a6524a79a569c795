"""``companion`` command line: the service (default) and its sub-commands.

Sub-commands live in their own modules, each exposing ``configure(parser)`` and
``run(args) -> int``; this file only dispatches. Errors the user can fix (bad config, bad
files, unreachable vehicle) are printed as one line on stderr with exit status 1 (2 for usage
errors, from argparse); tracebacks are reserved for bugs.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import sys
from collections.abc import Sequence

from companion import __version__
from companion.config import ConfigError, load_config

# name -> (module, help). Each module provides configure(parser) and run(args) -> int.
# A module that does not exist yet is simply not offered.
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("companion.sim.demo", "run the bundled SITL and the companion together on loopback"),
    "simulate": ("companion.cli.simulate", "fly a scenario in fast time, in-process (no sockets)"),
    "mission": ("companion.cli.mission", "download, upload or clear a vehicle's mission"),
    "status": ("companion.cli.status", "live table of tracks and threats seen on a link"),
    "campaign": ("companion.cli.campaign", "seeded encounter campaign on Dask (safety metrics at scale)"),
}


def _module_available(module: str) -> bool:
    return importlib.util.find_spec(module) is not None


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="companion",
        description="Detect-and-avoid companion service: watches traffic over MAVLink and "
        "re-plans the vehicle's mission around predicted conflicts.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    parser.add_argument("--config", metavar="FILE", help="companion YAML config (default: built-in defaults)")
    parser.add_argument("--connect", metavar="URL", help="vehicle link URL (overrides mavlink.connect)")
    parser.add_argument("--events", metavar="FILE", help="write decisions as JSON lines to FILE")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module, help_text) in SUBCOMMANDS.items():
        if not _module_available(module):
            continue
        p = sub.add_parser(name, help=help_text, description=help_text)
        importlib.import_module(module).configure(p)
        p.set_defaults(_module=module)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if getattr(args, "_module", None):
            return int(importlib.import_module(args._module).run(args) or 0)
        return _run_service(args)
    except ConfigError as exc:
        print(f"companion: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130


def _run_service(args: argparse.Namespace) -> int:
    cfg = load_config(args.config)
    if _module_available("companion.runtime.service"):
        from companion.runtime import service

        return service.run_from_cli(cfg, args)
    print(
        "companion: the MAVLink service is not built yet (see the service issue); "
        f"config {'from ' + args.config if args.config else '(defaults)'} is valid.",
        file=sys.stderr,
    )
    return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

"""`slam-prior` command line: parse, call, print, map errors to exit codes.

Each subcommand lives in `slam_prior/commands/<name>.py` with `HELP`, `add_arguments(parser)` and
`run(args) -> int`; `COMMANDS` below is the one explicit registry.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from slam_prior import __version__
from slam_prior.errors import SlamPriorError
from slam_prior.logs import configure_logging, log_repeated_warnings

# module names under slam_prior.commands, in --help order; the command is the name with '-' for '_'
COMMANDS = ["run", "info", "depth", "eval", "synth", "train", "export_onnx", "droid"]

EXIT_BAD_INPUT = 2


def _load_commands() -> dict:
    return {name: importlib.import_module(f"slam_prior.commands.{name}") for name in COMMANDS}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="slam-prior",
        description="Metric depth prior (Metric3D v2) for monocular dense SLAM.",
    )
    parser.add_argument("--version", action="version", version=f"slam-prior {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0,
                        help="more log output: -v this program's debug lines, -vv the libraries' too")
    parser.add_argument("-q", "--quiet", action="store_true", help="only warnings and errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, module in _load_commands().items():
        command = name.replace("_", "-")
        command_parser = sub.add_parser(command, help=module.HELP, description=module.HELP)
        module.add_arguments(command_parser)
        command_parser.set_defaults(_run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    configure_logging(args.quiet, args.verbose)
    if not getattr(args, "_run", None):
        parser.print_help()
        return EXIT_BAD_INPUT
    try:
        return int(args._run(args) or 0)
    except SlamPriorError as exc:
        print(f"slam-prior {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print(f"slam-prior {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # output piped into e.g. `head`, which closed early
        sys.stdout = None
        return 0
    finally:
        log_repeated_warnings()


if __name__ == "__main__":
    sys.exit(main())

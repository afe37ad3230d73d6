"""The ``algt`` command line: ``algt <command> --help`` for each command.

Each command lives in ``algt/commands/<name>.py`` (``-`` in a name is ``_`` in the module's) and defines ``HELP`` (one line),
``DESCRIPTION`` (with examples), ``add_arguments(parser)`` and ``run(args) -> int``.
Heavy imports (torch, ...) happen inside ``run`` so that ``algt --help`` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import sys

COMMANDS = ("oracle", "evaluate", "synth", "prepare", "train", "predict", "demo", "ablate", "paper-tables", "map",
            "export")


class _Parser(argparse.ArgumentParser):
    """Usage errors in one line, like every other bad input (exit code 2)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {' '.join(message.split())} (see '{self.prog} --help')\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="algt",
        description="algt: successor lane graphs from aerial imagery with transformers (ALGT).",
        epilog="Run 'algt <command> --help' for the options and examples of each command.",
    )
    from algt import __version__

    parser.add_argument("--version", action="version", version=f"algt {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="<command>")
    for name in COMMANDS:
        module_name = f"algt.commands.{name.replace('-', '_')}"
        if importlib.util.find_spec(module_name) is None:
            continue
        module = importlib.import_module(module_name)
        cmd = sub.add_parser(
            name,
            help=module.HELP,
            description=module.DESCRIPTION,
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        module.add_arguments(cmd)
        cmd.set_defaults(_run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "_run", None):
        parser.print_help()
        return 0
    try:
        return int(args._run(args) or 0)
    except KeyboardInterrupt:
        print("algt: interrupted", file=sys.stderr)
        return 130
    except (OSError, ValueError) as exc:  # bad input, or a file system that refuses: one line
        print(f"algt {args.command}: error: {error_line(exc)}", file=sys.stderr)
        return 2


def error_line(exc: BaseException) -> str:
    """One line naming the path and the problem (``OSError``'s own text is ``[Errno 2] ...: 'x'``)."""
    if isinstance(exc, OSError) and type(exc).__str__ is OSError.__str__ and exc.strerror:
        where = exc.filename if exc.filename is not None else None
        text = f"{where}: {exc.strerror}" if where is not None else exc.strerror
        if exc.filename2 is not None:
            text += f" (-> {exc.filename2})"
    else:
        text = str(exc) or type(exc).__name__
    return " ".join(text.split())  # one line, whatever the message held


if __name__ == "__main__":
    sys.exit(main())

"""The ``flycam-sitl`` command line: one sub-command per app module.

Each sub-command lives in its own module exposing ``HELP`` (one line), ``add_arguments(parser)`` and
``run(args) -> int``. Modules keep heavy imports inside ``run`` so that ``--help`` stays fast.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import signal
import sys
from collections.abc import Sequence

PROG = "flycam-sitl"

# sub-command -> module path. Order is the order shown by --help.
COMMANDS: dict[str, str] = {
    "fly": "flycam_sitl.apps.fly",
    "sitl": "flycam_sitl.apps.sitl.cli",
    "agent": "flycam_sitl.apps.agent.cli",
    "target": "flycam_sitl.apps.target",
    "traffic": "flycam_sitl.apps.traffic.cli",
    "campaign": "flycam_sitl.apps.campaign.cli",
    "report": "flycam_sitl.apps.campaign.report_cli",
    "lee2010": "flycam_sitl.apps.lee2010",
    "router": "flycam_sitl.apps.router",
    "replay": "flycam_sitl.apps.replay.cli",
    "view": "flycam_sitl.apps.view.cli",
}


class _Parser(argparse.ArgumentParser):
    """argparse that reports a bad argument as one line on stderr and exits with code 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        if self.prog == PROG:  # no (or an unknown) sub-command: show what there is
            self.print_usage(sys.stderr)
            if "invalid choice" not in message:  # argparse lists the choices there already
                message += f" (one of: {', '.join(COMMANDS)})"
            message += f"; {PROG} COMMAND --help shows its options"
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(2)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog=PROG, description=__doc__.splitlines()[0] if __doc__ else None)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for name, module_path in COMMANDS.items():
        module = importlib.import_module(module_path)  # a missing module is a packaging error: say so, loudly
        p = sub.add_parser(name, help=module.HELP, description=module.HELP)
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run one sub-command. SIGINT/SIGTERM are handled from the first line on (apps/stopping.py): one during the
    start-up (the parser imports every command module) stops the command at once, with 128 + the signal's number."""
    from flycam_sitl.apps import parent_death, stopping

    program = argv is None  # the flycam-sitl program (else a caller's process: a test, cli_in_process)
    with stopping.installed(PROG, restore=not program):  # a program keeps the handler to its very end
        try:
            parent_death.watch_parent()  # started by fly or a test kit: end when that parent dies
            parser = build_parser()
            args = parser.parse_args(argv)
            code = int(args._run(args) or 0)
        except KeyboardInterrupt as exc:
            signum = exc.signum if isinstance(exc, stopping.Interrupted) else 2
            command = f"{PROG} {argv[0] if argv else _command_of(sys.argv)}".rstrip()
            _say_stopped(f"{command}: stopped by {signal.Signals(signum).name} during start-up\n")
            code = stopping.exit_code(signum)
        if program:
            stopping.exit_now(code)
        return code


def _command_of(argv: list[str]) -> str:
    return next((a for a in argv[1:] if a in COMMANDS), "")


def _say_stopped(text: str) -> None:
    with contextlib.suppress(OSError, ValueError):
        sys.stderr.write(text)
        sys.stderr.flush()


if __name__ == "__main__":
    raise SystemExit(main())

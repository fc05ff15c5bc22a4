"""``python -m pytest_marl <command>``: tools that work on a run's files outside pytest.

python -m pytest_marl salvage PATH.mcap.part [-o OUT.mcap]   recover an interrupted case log
"""

from __future__ import annotations

import argparse
import sys


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m pytest_marl", description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True)
    salvage = commands.add_parser("salvage", help="recover what an interrupted .mcap.part log holds")
    salvage.add_argument("path")
    salvage.add_argument("-o", "--output", default=None, help="where to write (default: the name without .part)")
    args = parser.parse_args(argv)
    if args.command == "salvage":
        from .logs import salvage as recover

        try:
            log = recover(args.path, args.output)
        except (OSError, ValueError) as exc:
            print(f"cannot salvage {args.path}: {exc}", file=sys.stderr)
            return 1
        counts = ", ".join(f"{len(v)} on {k}" for k, v in sorted(log.messages.items())) or "no messages"
        print(f"salvaged {log.path}: {counts}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

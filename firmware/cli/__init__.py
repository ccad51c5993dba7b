"""``hil-run``: run the pod on the simulated backend, or one board on Linux.

The only firmware module that may reach a backend, and only through the board loader.
Bad input (a flag, a scenario or board file) gets one clear line and exit status 2, and
no run directory is left behind.
"""

from __future__ import annotations

import argparse
import logging
import sys


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2, no traceback
        self.exit(2, f"hil-run: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="hil-run", description="Run the hyperloop pod runtime.")
    p.add_argument("--backend", choices=("sim", "linux"), default="sim")
    p.add_argument("--scenario", default="nominal", help="built-in name or YAML file")
    p.add_argument("--seed", type=int, help="overrides the scenario's seed")
    p.add_argument("--duration", type=float, help="seconds of simulated time (overrides)")
    p.add_argument("--out", help="run directory (default runs/<UTC time>-<scenario>)")
    p.add_argument("--realtime", action="store_true", help="pace the simulation to wall time")
    p.add_argument("--board", help="board file (linux backend)")
    p.add_argument("--can", metavar="INTERFACE:CHANNEL",
                   help="sim backend, hybrid mode: sim physics and device models, but each node "
                        "in its own process on this python-can bus (e.g. socketcan:vcan0)")
    p.add_argument("--list-scenarios", action="store_true", help="print built-in scenarios")
    p.add_argument("--quiet", action="store_true", help="no summary table")
    p.add_argument("-v", "--verbose", action="store_true")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    from firmware.cli.run import InputError, run_from_args

    try:
        return run_from_args(args)
    except InputError as exc:
        print(f"hil-run: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("hil-run: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

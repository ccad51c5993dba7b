"""``hil-run``: run the pod on the simulated backend, or one board on Linux.

``hil-run sweep ...`` runs one scenario over many seeds in parallel processes
(``firmware.cli.sweep``); every other command line is the single run, as before.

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
    p = _Parser(prog="hil-run", description="Run the hyperloop pod runtime.",
                epilog="Monte Carlo over seeds: hil-run sweep --help")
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


def build_sweep_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="hil-run sweep",
                description="Run one scenario over N seeds in parallel worker processes and "
                            "write aggregate figures (sweep.json) and a table.")
    p.add_argument("--scenario", default="nominal", help="built-in name or YAML file")
    p.add_argument("--seeds", type=int, default=10, metavar="N",
                   help="number of seeds (default 10)")
    p.add_argument("--seed-start", type=int, metavar="SEED",
                   help="first seed (default the scenario's seed); seeds are consecutive")
    p.add_argument("--workers", type=int, default=1, metavar="K",
                   help="worker processes (default 1, capped at the CPU count)")
    p.add_argument("--duration", type=float, help="seconds of simulated time (overrides)")
    p.add_argument("--out", help="sweep directory (default runs/<UTC time>-sweep-<scenario>)")
    p.add_argument("--quiet", action="store_true", help="no table")
    p.add_argument("-v", "--verbose", action="store_true",
                   help="also show the runs' log lines (emergencies etc.)")
    return p


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    sweep = bool(argv) and argv[0] == "sweep"
    args = build_sweep_parser().parse_args(argv[1:]) if sweep else build_parser().parse_args(argv)
    # a sweep's runs are many: their warnings (each emergency) only with -v
    quiet_level = logging.ERROR if sweep else logging.WARNING
    logging.basicConfig(level=logging.DEBUG if args.verbose else quiet_level,
                        format="%(levelname)s %(name)s: %(message)s")
    from firmware.cli.run import InputError, run_from_args

    try:
        if sweep:
            from firmware.cli.sweep import sweep_from_args

            return sweep_from_args(args)
        return run_from_args(args)
    except InputError as exc:
        print(f"hil-run: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("hil-run: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

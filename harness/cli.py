"""``hil-run``: run the pod on the simulated backend, or one board on Linux.

``hil-run sweep ...`` runs one scenario over many seeds in parallel processes
(``harness.sweep``); ``hil-run decode LOG`` exports a CAN log's DBC signals to CSV
(``harness.decode``); ``hil-run check --board FILE`` validates board files without
hardware (``harness.check``); every other command line is the single run.

The only firmware module that may reach a backend, and only through the board loader.
Bad input (a flag, a scenario or board file) gets one clear line and exit status 2, and
no run directory is left behind. Exit statuses (``EXIT_CODES``) are what CI reads.
"""

from __future__ import annotations

import argparse
import logging
import sys
import tempfile
import traceback

from harness.exits import (  # noqa: F401 - the statuses are part of this module's interface
    EXIT_EXPECTATION,
    EXIT_INPUT,
    EXIT_INTERNAL,
    EXIT_OK,
    EXIT_SIGINT,
    EXIT_SIGTERM,
    OneLineParser,
)

EXIT_CODES = """exit status:
  0    the run completed and every expectation holds
  1    an expectation failed (each printed as EXPECTATION FAILED: ...)
  2    bad input (flag, scenario or board file, --out): one line naming file, field and
       value, refused before the first tick, nothing left on disk
  3    internal error of the tool: one line on stderr, the traceback in the run
       directory's error.txt (or the file the line names)
  130  stopped by SIGINT (Ctrl-C) at a tick boundary: the run directory holds everything
       up to that tick, summary.json says completed: false and stopped_by
  143  stopped by SIGTERM (systemctl stop, a CI timeout): the same as 130"""


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="hil-run", description="Run the hyperloop pod runtime.",
                formatter_class=argparse.RawDescriptionHelpFormatter,
                epilog="Monte Carlo over seeds: hil-run sweep --help; CAN log to CSV: "
                       "hil-run decode --help; board files without hardware: hil-run check "
                       "--help\n\n" + EXIT_CODES)
    p.add_argument("--backend", choices=("sim", "linux"), default="sim",
                   help="sim: the whole pod in the lockstep simulation (default); linux: "
                        "one board's node(s) on its devices")
    p.add_argument("--scenario", default="nominal",
                   help="built-in name or YAML file (default nominal)")
    p.add_argument("--seed", type=int, help="overrides the scenario's seed")
    p.add_argument("--duration", type=float, help="seconds of simulated time (overrides)")
    p.add_argument("--out", help="run directory (default runs/<UTC time>-<scenario>)")
    p.add_argument("--junit", metavar="FILE",
                   help="also write the expectations as JUnit XML (one test case each)")
    p.add_argument("--realtime", action="store_true", help="pace the simulation to wall time")
    p.add_argument("--board", help="board file (linux backend)")
    p.add_argument("--boards", metavar="DIR",
                   help="sim backend: the pod's board files from DIR (and DIR/sim/pod.toml, "
                        "DIR/sim/<board>.toml overlays where present), not the packaged ones")
    p.add_argument("--blackbox", metavar="DIR",
                   help="linux backend: CAN frames and fault events are kept here (default "
                        "/var/lib/pod/blackbox/<board>; 'none': off)")
    p.add_argument("--blackbox-max-mb", type=float, metavar="MB",
                   help="linux backend: size bound of the black box in MiB (default 64)")
    p.add_argument("--can", metavar="INTERFACE:CHANNEL",
                   help="sim backend, hybrid mode: sim physics and device models, but each node "
                        "in its own process on this python-can bus (e.g. socketcan:vcan0)")
    p.add_argument("--list-scenarios", action="store_true", help="print built-in scenarios")
    p.add_argument("--quiet", action="store_true", help="no summary table")
    p.add_argument("-v", "--verbose", action="store_true")
    return p


def build_sweep_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="hil-run sweep", error_prog="hil-run",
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


def _internal_error(exc: BaseException, saved: object = None) -> int:
    """One line on stderr; the traceback in the run directory (``saved``) or a temp file."""
    from harness.scenario import bounded

    path = saved
    if path is None:
        try:
            with tempfile.NamedTemporaryFile("w", prefix="hil-run-error-", suffix=".txt",
                                             delete=False) as fh:
                fh.write("".join(traceback.format_exception(exc)))
                path = fh.name
        except OSError:
            path = "(not saved: no writable temp directory)"
    print(f"hil-run: internal error: {bounded(f'{type(exc).__name__}: {exc}', 300)} "
          f"(traceback in {path})", file=sys.stderr)
    return EXIT_INTERNAL


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv and argv[0] == "decode":
        from harness.decode import main as decode_main

        return decode_main(argv[1:])
    if argv and argv[0] == "check":
        from harness.check import main as check_main

        return check_main(argv[1:])
    sweep = bool(argv) and argv[0] == "sweep"
    args = build_sweep_parser().parse_args(argv[1:]) if sweep else build_parser().parse_args(argv)
    # a sweep's runs are many: their warnings (each emergency) only with -v
    quiet_level = logging.ERROR if sweep else logging.WARNING
    logging.basicConfig(level=logging.DEBUG if args.verbose else quiet_level,
                        format="%(levelname)s %(name)s: %(message)s")
    from harness.run import run_from_args
    from harness.types import InputError, InternalError

    try:
        if sweep:
            from harness.sweep import sweep_from_args

            return sweep_from_args(args)
        return run_from_args(args, argv)
    except InputError as exc:
        from harness.scenario import bounded

        print(f"hil-run: error: {bounded(str(exc))}", file=sys.stderr)
        return EXIT_INPUT
    except InternalError as exc:
        print(f"hil-run: internal error: {exc} (traceback in {exc.path})", file=sys.stderr)
        return EXIT_INTERNAL
    except KeyboardInterrupt:
        print("hil-run: interrupted", file=sys.stderr)
        return EXIT_SIGINT
    except BrokenPipeError:  # stdout closed early (| head): as a tool killed by SIGPIPE
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except Exception as exc:  # noqa: BLE001 - exit 3 and one line, never a bare traceback
        return _internal_error(exc)


if __name__ == "__main__":
    sys.exit(main())

"""The board entry point: one board's node(s) on the Linux backends.

What the systemd unit runs (``pod-board --board FILE``; ``hil-run --backend linux --board
FILE`` delegates here with the same flags). It carries neither the report nor the sweeps and
imports no matplotlib (an import contract).

Builds the board through the board loader (``boards.loader.build_linux``), sets the nodes
up, tells systemd READY=1, and runs the scheduler on the monotonic clock until
``--duration`` seconds have passed (default: forever) or SIGTERM/SIGINT arrives. The loop
pings the systemd watchdog from its ``on_tick`` hook (``hal.linux.watchdog``), so a hung
loop is killed and restarted by systemd (``deploy/pod-<board>.service``). A node that
crashes ends the run with status 1: on a board that is a firmware crash, and systemd's
``Restart=on-failure`` is the reset.

Exit status: 0 after ``--duration``, 1 when a node crashed, 2 for a bad board file or
missing hardware (one line, no traceback), 130 after SIGINT, 143 after SIGTERM (128 + the
signal, as the sim backend; the units declare ``SuccessExitStatus=143``, so
``systemctl stop`` is a clean stop). With ``--out DIR`` a ``summary.json`` (the ``nodes``
block as in the sim run, plus CAN, clock, watchdog and black-box figures) is written
atomically into DIR at exit; DIR may already exist (a restarted service overwrites its last
summary).

Black box (``boards.blackbox``): the frames the node(s) receive and send and the
runtime's fault events go to ``--blackbox DIR`` (default ``/var/lib/pod/blackbox/<board>``,
``none`` for off), at most ``--blackbox-max-mb`` (default 64 MiB), flushed and fsynced every
0.5 s of the loop's clock. A black box that cannot write is logged once and counted; the
node runs on.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import time
from pathlib import Path
from typing import Any

FOREVER_NS = 2**62
BLACKBOX_ROOT = Path("/var/lib/pod/blackbox")
BLACKBOX_MAX_MB = 64.0
#: below this a bound holds too few frames to be of use (and too few files to rotate)
BLACKBOX_MIN_MB = 0.01


class BoardInputError(Exception):
    """Bad input for a board run (a flag, the board file, missing hardware): one line, exit 2."""


class _StopLoop(BaseException):
    """Raised from an ``on_tick`` hook to leave the loop at a tick boundary (a
    BaseException, so the scheduler's per-node ``except Exception`` never takes it for a
    node crash)."""


def _node_block(node: Any, elapsed_ns: int) -> dict[str, Any]:
    st = node.stats
    return {"ticks": st.ticks, "overruns": st.overruns,
            "tick_cost_us_p50": round(st.percentile_us(50), 2),
            "tick_cost_us_p99": round(st.percentile_us(99), 2),
            "load_pct": round(st.load_pct(elapsed_ns), 3),
            "tx_frames": node.tx_frames, "tx_errors": node.tx_errors,
            "tx_saturations": dict(sorted(node.tx_saturations.items())),
            "tx_invalid": dict(sorted(node.tx_invalid.items())),
            "rx_accepted": node.rx.accepted, "rx_dropped": dict(node.rx.dropped)}


def build_linux_summary(asm: Any, elapsed_ns: int, wall_s: float, stopped_by: str,
                        notifier: Any) -> dict[str, Any]:
    board = asm.boards[0]
    sensors: dict[str, Any] = {}
    for n in asm.nodes:
        sensors.update(n.sensor_health())
    summary: dict[str, Any] = {
        "backend": "linux",
        "board": board.board,
        "duration_s": round(elapsed_ns / 1e9, 3),
        "wall_s": round(wall_s, 3),
        "stopped_by": stopped_by,
        "nodes": {n.name: _node_block(n, elapsed_ns) for n in asm.nodes},
        "sensors": dict(sorted(sensors.items())),
        "crashed": {n.name: n.crashed for n in asm.nodes if n.crashed},
        "can": {name: bus.as_summary() for name, bus in asm.extras.get("can_buses", {}).items()
                if hasattr(bus, "as_summary")},
        "watchdog": {"notify_socket": bool(notifier.enabled), "pings": notifier.pings,
                     "watchdog_usec": notifier.watchdog_usec},
    }
    clock_summary = getattr(asm.clock, "as_summary", None)
    if clock_summary is not None:
        summary["clock"] = clock_summary()
    for n in asm.nodes:
        extra = n.summary()
        if extra:
            summary.setdefault("node_detail", {})[n.name] = extra
    return summary


def exit_status(crashed: bool, stopped_by: str) -> int:
    """1 for a crash, 128 + the signal for SIGINT / SIGTERM, else 0."""
    if crashed:
        return 1
    return {"SIGINT": 128 + signal.SIGINT, "SIGTERM": 128 + signal.SIGTERM}.get(stopped_by, 0)


def blackbox_options(args: argparse.Namespace, board: str) -> tuple[Path | None, int]:
    """(directory or None for off, size bound in bytes) from ``--blackbox`` and
    ``--blackbox-max-mb``; ``board`` names the default directory."""
    value = getattr(args, "blackbox", None)
    mb = getattr(args, "blackbox_max_mb", None)
    mb = BLACKBOX_MAX_MB if mb is None else mb
    if not (math.isfinite(mb) and mb >= BLACKBOX_MIN_MB):
        raise BoardInputError(f"--blackbox-max-mb {mb:g}: must be at least {BLACKBOX_MIN_MB:g}")
    if value is not None and value.strip().lower() == "none":
        return None, 0
    directory = BLACKBOX_ROOT / board if value is None else Path(value)
    return directory, int(mb * 1024 * 1024)


def _boot_id() -> str | None:
    # CLOCK_MONOTONIC restarts with each boot: this names the boot a black box's times are of
    try:
        return Path("/proc/sys/kernel/random/boot_id").read_text().strip()
    except OSError:
        return None


def open_blackbox(asm: Any, directory: Path, max_bytes: int) -> Any:
    """The board's black box, open, its ``start`` event written and the nodes' buses tapped
    (before the nodes' ``setup``)."""
    from boards.blackbox import BlackBox
    from hal.linux.fsync import BackgroundFsync

    board = asm.boards[0]
    channel = board.can[0].channel if board.can else "can0"
    bb = BlackBox(directory, max_bytes, asm.clock.now_ns, channel=channel,
                  syncer=BackgroundFsync())
    bb.open()
    # the one CLOCK_REALTIME read: it places the run (monotonic times) in the calendar
    bb.event("start", board=board.board, nodes=[n.name for n in asm.nodes], channel=channel,
             pid=os.getpid(), realtime=round(time.time(), 3), boot_id=_boot_id(),
             max_bytes=max_bytes, previous_stop=bb.previous_stop)
    bb.tap(asm.nodes)
    return bb


def write_summary(out: Path, summary: dict[str, Any]) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    final = out / "summary.json"
    tmp = out / "summary.json.partial"
    tmp.write_text(json.dumps(summary, indent=2, sort_keys=True, default=str) + "\n")
    os.replace(tmp, final)
    return final


def run_linux(args: argparse.Namespace) -> int:
    from boards.loader import build_linux
    from boards.schema import BoardFileError
    from firmware.runtime.scheduler import RateTableError, Scheduler
    from hal.errors import DeviceNotFoundError, HalError
    from hal.linux.watchdog import SystemdNotifier

    duration = getattr(args, "duration", None)
    if duration is not None and not (duration > 0 and math.isfinite(duration)):
        raise BoardInputError(f"--duration {duration}: must be a positive number of seconds")
    out = Path(args.out) if getattr(args, "out", None) else None
    if out is not None and out.exists() and not out.is_dir():
        raise BoardInputError(f"--out {out}: exists and is not a directory")
    quiet = bool(getattr(args, "quiet", False))
    blackbox_options(args, "board")  # bad values fail before any hardware is opened

    try:
        asm = build_linux(args.board)
    except BoardFileError as exc:
        raise BoardInputError(str(exc)) from None
    except DeviceNotFoundError as exc:
        raise BoardInputError(str(exc)) from None
    except HalError as exc:
        raise BoardInputError(f"hardware error: {exc}") from None

    handles = asm.extras.get("handles")
    bb_dir, bb_bytes = blackbox_options(args, asm.boards[0].board)
    try:
        bb = open_blackbox(asm, bb_dir, bb_bytes) if bb_dir is not None else None
    except BaseException:
        if handles is not None:
            handles.close_all()
        raise
    stop: dict[str, str] = {}
    previous: dict[int, Any] = {}

    def on_signal(signum: int, _frame: Any) -> None:
        stop.setdefault("by", signal.Signals(signum).name)

    for sig in (signal.SIGTERM, signal.SIGINT):
        try:
            previous[sig] = signal.signal(sig, on_signal)
        except ValueError:  # not the main thread (embedded use): no signal handling
            pass

    def status() -> str:
        return ", ".join(f"{n.name} ticks {n.stats.ticks} overruns {n.stats.overruns} "
                         f"tx_err {n.tx_errors}" for n in asm.nodes)

    notifier = SystemdNotifier(status_fn=status)
    stopped_by = "duration" if duration is not None else "running"
    wall0 = time.perf_counter()
    t0 = asm.clock.now_ns()
    failure: BaseException | None = None
    summary: dict[str, Any] = {}
    try:
        try:
            for node in asm.nodes:
                node.setup()
            sched = Scheduler(asm.clock, asm.nodes, cost_ns=time.perf_counter_ns)
        except RateTableError as exc:
            raise BoardInputError(str(exc)) from None

        def check_stop(_t_ns: int) -> None:
            if "by" in stop:
                raise _StopLoop(stop["by"])
            crashed = [n.name for n in asm.nodes if n.crashed]
            if crashed:
                stop["by"] = "crash"
                raise _StopLoop("crash")

        sched.on_tick.append(notifier.on_tick)
        if bb is not None:
            bb.watch(asm.nodes, asm.extras.get("can_buses"), notifier)
            sched.on_tick.append(bb.on_tick)
        sched.on_tick.append(check_stop)
        t0 = sched.t0_ns
        names = ", ".join(n.name for n in asm.nodes)
        notifier.ready(f"running {names} on {asm.boards[0].board}", t_ns=asm.clock.now_ns())
        if not quiet:
            span = f"{duration:g} s" if duration is not None else "until stopped"
            print(f"hil-run: {asm.boards[0].board}: running {names} ({span})", flush=True)
        t_end = t0 + int(round(duration * 1e9)) if duration is not None else FOREVER_NS
        try:
            sched.run_until(t_end)
        except _StopLoop as s:
            stopped_by = str(s)
        except KeyboardInterrupt:
            stopped_by = "SIGINT"
        notifier.stopping(f"stopped ({stopped_by})")
    except BaseException as exc:
        failure = exc
        raise
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        elapsed = asm.clock.now_ns() - t0
        wall = time.perf_counter() - wall0
        crashed = {n.name: n.crashed for n in asm.nodes if n.crashed}
        status = exit_status(bool(crashed), stopped_by)
        try:
            summary = build_linux_summary(asm, elapsed, wall, stopped_by, notifier)
        finally:
            notifier.close()
            if bb is not None:
                if failure is not None:
                    why = f"error: {type(failure).__name__}: {failure}"
                    bb.close(reason=why, exit_status=None, crashed=crashed)
                else:
                    bb.close(reason=stopped_by, exit_status=status, crashed=crashed,
                             duration_s=round(elapsed / 1e9, 3),
                             ticks={n.name: n.stats.ticks for n in asm.nodes})
                summary["blackbox"] = bb.as_summary()
            if handles is not None:
                handles.close_all()
    if out is not None:
        path = write_summary(out, summary)
        if not quiet:
            print(f"summary: {path}")
    if not quiet:
        for name, n in summary["nodes"].items():
            print(f"{name:8s} ticks {n['ticks']:7d}  overruns {n['overruns']:5d}  "
                  f"p50 {n['tick_cost_us_p50']:8.1f} us  p99 {n['tick_cost_us_p99']:8.1f} us  "
                  f"tx {n['tx_frames']} (errors {n['tx_errors']})")
        print(f"stopped by {stopped_by}")
    for name, why in summary["crashed"].items():
        print(f"hil-run: node {name} crashed: {why}")
    return status


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2, no traceback
        self.exit(2, f"pod-board: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="pod-board", description="Run one board's node(s) on its devices "
                "(the systemd unit's command).")
    p.add_argument("--board", required=True, help="board file")
    p.add_argument("--duration", type=float, help="seconds to run (default: until stopped)")
    p.add_argument("--out", help="directory for summary.json at exit")
    p.add_argument("--blackbox", metavar="DIR",
                   help="CAN frames and fault events are kept here (default "
                        "/var/lib/pod/blackbox/<board>; 'none': off)")
    p.add_argument("--blackbox-max-mb", type=float, metavar="MB",
                   help="size bound of the black box in MiB (default 64)")
    p.add_argument("--quiet", action="store_true", help="no summary table")
    p.add_argument("-v", "--verbose", action="store_true")
    return p


def main(argv: list[str] | None = None) -> int:
    import logging
    import sys

    args = build_parser().parse_args(sys.argv[1:] if argv is None else argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    try:
        return run_linux(args)
    except BoardInputError as exc:
        print(f"pod-board: error: {str(exc)[:800]}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 128 + signal.SIGINT


if __name__ == "__main__":
    raise SystemExit(main())

"""``hil-run decode LOG [--out FILE.csv] [--dbc FILE]``: a CAN log as a CSV of signals.

Reads a BLF (or any format ``can.LogReader`` knows by its suffix: .asc, .csv, .log, .trc,
.mf4 ...) with python-can and decodes every frame with the DBC (the project's
``bus/pod.dbc`` by default, loaded as the runtime loads it). One row per frame:

    t_s, id, name, <MESSAGE>.<signal> ...

``t_s`` is seconds from the log's start (``msg.timestamp - reader.start_timestamp`` for a
BLF: a run's BLF header carries the wall-clock start while its frames carry simulated time
from that start; formats without a start time count from the first frame), ``id`` the
identifier in hex, ``name`` the DBC message. The signal columns are every signal of every
DBC message, in DBC order, so two runs' CSVs have the same header; a row leaves empty what
its message lacks. Values are the DBC's physical values (scaled; choices as numbers).

A frame the DBC does not know (identifier, or standard/extended mismatch), one of the
wrong length or one cantools cannot decode gets a row with what is known (time, id, name)
and is counted; values outside a signal's DBC range are written and counted. The counts go
to stderr, never a traceback. A file that is not a CAN log (missing, garbage, a BLF cut
short of the size its header states) exits 2 with one line and writes nothing. A BLF whose
writer was killed before it finalised the header (a ``kill -9`` of a run) holds complete
containers: its frames are decoded and a note says the file was not finalised.

The CSV is written to ``FILE.csv.tmp`` and renamed when complete; ``--out -`` writes to
stdout.
"""

from __future__ import annotations

import argparse
import csv
import os
import sys
from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

import can

from harness.exits import EXIT_INPUT, EXIT_OK, OneLineParser

#: python-can's BLF file header size: an unfinalised header states this as the file size
_BLF_HEADER_SIZE = int(getattr(can.io.blf, "FILE_HEADER_SIZE", 144))


class DecodeInputError(Exception):
    """Input that cannot be decoded: one line, exit 2."""


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="hil-run decode",
                description="Decode a CAN log (BLF, or any format python-can reads by "
                            "suffix) with the DBC into a CSV: t_s, id, name, then one column "
                            "per DBC signal.")
    p.add_argument("log", help="the CAN log, e.g. a run directory's can.blf")
    p.add_argument("--out", metavar="FILE.csv",
                   help="output CSV (default: beside the log, <name>.csv); - for stdout")
    p.add_argument("--dbc", metavar="FILE", help="DBC file (default: the project's pod.dbc)")
    return p


def _default_out(log: Path) -> Path:
    out = log.with_suffix(".csv")
    return out if out != log else log.with_name(log.stem + ".decoded.csv")


def _load_dbc(path: str | None) -> Any:
    from bus.dictionary import load_database

    try:
        return load_database(Path(path) if path else None)
    except FileNotFoundError:
        raise DecodeInputError(f"--dbc {path}: no such file") from None
    except Exception as exc:  # noqa: BLE001 - cantools raises many types for a bad file
        raise DecodeInputError(f"--dbc {path}: not a usable DBC: "
                               f"{type(exc).__name__}: {_first_line(exc)}") from None


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return (text.splitlines()[0] if text else type(exc).__name__)[:200]


def _check_blf(path: Path) -> tuple[Any, bool]:
    """Open a BLF: (reader, finalised). A BLF whose header states more bytes than the file
    holds was cut short (refused); one whose header was never finalised (the writer was
    killed) is read for the complete containers it holds."""
    actual = path.stat().st_size
    with path.open("rb") as fh:
        signature = fh.read(4)
    if signature != b"LOGG":
        raise DecodeInputError(f"{path}: " + ("empty file, not a CAN log" if actual == 0 else
                                              "not a BLF file (no LOGG signature)"))
    if actual < _BLF_HEADER_SIZE:
        raise DecodeInputError(f"{path}: truncated BLF: {actual} bytes, shorter than its "
                               f"{_BLF_HEADER_SIZE}-byte header")
    try:
        reader = can.BLFReader(str(path))
    except Exception as exc:  # noqa: BLE001 - struct.error, BLFParseError, OSError ...
        raise DecodeInputError(f"{path}: not a BLF file ({_first_line(exc)})") from None
    stated = int(getattr(reader, "file_size", 0) or 0)
    finalised = stated > _BLF_HEADER_SIZE
    if finalised and actual < stated:
        reader.stop()
        raise DecodeInputError(f"{path}: truncated BLF: its header states {stated} bytes, "
                               f"the file has {actual}")
    return reader, finalised


def _open_log(path: Path) -> tuple[Any, bool]:
    """(reader, finalised) for any log python-can reads by suffix."""
    if not path.exists():
        raise DecodeInputError(f"{path}: no such file")
    if path.is_dir():
        raise DecodeInputError(f"{path}: is a directory, not a CAN log")
    if path.suffix.lower() == ".blf":
        return _check_blf(path)
    try:
        return can.LogReader(str(path)), True
    except ValueError as exc:  # python-can: unknown suffix
        raise DecodeInputError(f"{path}: not a CAN log python-can reads "
                               f"({_first_line(exc)})") from None
    except Exception as exc:  # noqa: BLE001 - each reader fails its own way on garbage
        raise DecodeInputError(f"{path}: not a readable CAN log ({_first_line(exc)})") from None


class _Columns:
    """The signal columns of a DBC and where each message's signals go in a row."""

    def __init__(self, db: Any) -> None:
        self.header = ["t_s", "id", "name"]
        #: (frame id, extended) -> (message, [(signal name, column index, low, high)])
        self.by_key: dict[tuple[int, bool], tuple[Any, list[tuple[str, int, Any, Any]]]] = {}
        for m in sorted(db.messages, key=lambda m: (m.is_extended_frame, m.frame_id)):
            cols = []
            for sig in m.signals:
                cols.append((sig.name, len(self.header), sig.minimum, sig.maximum))
                self.header.append(f"{m.name}.{sig.name}")
            self.by_key[(m.frame_id, bool(m.is_extended_frame))] = (m, cols)


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return str(int(v))
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return f"{v:.12g}"
    return str(v)


class Counts:
    """What the decoder met: frames, and every frame it could not fully decode, by why."""

    def __init__(self) -> None:
        self.frames = 0
        self.decoded = 0
        self.unknown_ids: Counter[str] = Counter()
        self.failed: Counter[str] = Counter()  # "<MESSAGE>: <why>"
        self.out_of_range: Counter[str] = Counter()  # "<MESSAGE>.<signal>"
        self.skipped: Counter[str] = Counter()  # error and remote frames

    def report(self, stream: IO[str]) -> None:
        def top(c: Counter[str]) -> str:
            items = [f"{k} x{n}" for k, n in c.most_common(8)]
            more = len(c) - 8
            return ", ".join(items) + (f", and {more} more" if more > 0 else "")

        def n(count: int, what: str) -> str:
            return f"{count} {what}{'' if count == 1 else 's'}"

        print(f"hil-run decode: {n(self.frames, 'frame')}, {self.decoded} decoded",
              file=stream)
        if self.unknown_ids:
            print(f"hil-run decode: {n(sum(self.unknown_ids.values()), 'frame')} with an "
                  f"identifier the DBC does not know: {top(self.unknown_ids)}", file=stream)
        if self.failed:
            print(f"hil-run decode: {n(sum(self.failed.values()), 'frame')} failed to decode: "
                  f"{top(self.failed)}", file=stream)
        if self.out_of_range:
            print(f"hil-run decode: {n(sum(self.out_of_range.values()), 'value')} outside "
                  f"the DBC range (written as decoded): {top(self.out_of_range)}", file=stream)
        if self.skipped:
            print(f"hil-run decode: {n(sum(self.skipped.values()), 'frame')} without "
                  f"signals: {top(self.skipped)}", file=stream)


def _id_text(msg: can.Message) -> str:
    return f"0x{msg.arbitration_id:08X}" if msg.is_extended_id else \
        f"0x{msg.arbitration_id:03X}"


def decode_rows(reader: Any, db: Any, counts: Counts) -> Iterator[list[str]]:
    """The CSV rows (header first) of every frame ``reader`` yields."""
    cols = _Columns(db)
    width = len(cols.header)
    yield cols.header
    start = getattr(reader, "start_timestamp", None)
    for msg in reader:
        counts.frames += 1
        if start is None:
            start = msg.timestamp  # no start in the file: count from the first frame
        row = [""] * width
        row[0] = f"{msg.timestamp - start:.6f}"
        if msg.is_error_frame:
            counts.skipped["error frame"] += 1
            row[2] = "ERROR_FRAME"
            yield row
            continue
        row[1] = _id_text(msg)
        entry = cols.by_key.get((msg.arbitration_id, bool(msg.is_extended_id)))
        if entry is None:
            counts.unknown_ids[row[1]] += 1
            yield row
            continue
        m, sigs = entry
        row[2] = m.name
        if msg.is_remote_frame:
            counts.skipped[f"{m.name} remote"] += 1
            yield row
            continue
        data = bytes(msg.data)
        if len(data) != m.length:
            counts.failed[f"{m.name}: {len(data)} bytes, the DBC says {m.length}"] += 1
            yield row
            continue
        try:
            values = m.decode(data, decode_choices=False, scaling=True)
        except Exception as exc:  # noqa: BLE001 - cantools raises several types
            counts.failed[f"{m.name}: {type(exc).__name__}"] += 1
            yield row
            continue
        for name, i, lo, hi in sigs:
            v = values.get(name)
            if v is None:
                continue
            row[i] = _value(v)
            if isinstance(v, int | float) and ((lo is not None and v < lo - 1e-9 * abs(lo))
                                               or (hi is not None and v > hi + 1e-9 * abs(hi))):
                counts.out_of_range[f"{m.name}.{name}"] += 1
        counts.decoded += 1
        yield row


def main(argv: list[str]) -> int:
    """``hil-run decode`` with its arguments (``argv`` without the ``decode`` word)."""
    args = build_parser().parse_args(argv)
    log = Path(args.log)
    out = None if args.out == "-" else Path(args.out) if args.out else _default_out(log)
    counts = Counts()
    tmp = None if out is None else out.with_name(out.name + ".tmp")
    torn = None
    try:
        db = _load_dbc(args.dbc)
        if out is not None and out.exists() and out.resolve() == log.resolve():
            raise DecodeInputError(f"--out {out}: is the log itself")
        if out is not None and out.is_dir():
            raise DecodeInputError(f"--out {out}: is a directory")
        reader, finalised = _open_log(log)
        try:
            with (open(tmp, "w", newline="", encoding="utf-8") if tmp is not None
                  else _Stdout()) as fh:
                writer = csv.writer(fh, lineterminator="\n")
                try:
                    for row in decode_rows(reader, db, counts):
                        writer.writerow(row)
                except OSError:
                    raise
                except Exception as exc:  # noqa: BLE001 - a damaged object inside the log
                    why = f"{type(exc).__name__}: {_first_line(exc)}"
                    if finalised:
                        raise DecodeInputError(f"{log}: damaged after {counts.frames} frames "
                                               f"({why})") from None
                    torn = why  # a killed writer's last object: keep what was read
        finally:
            reader.stop()
        if counts.frames == 0 and log.suffix.lower() != ".blf" and log.stat().st_size > 0:
            # the text readers skip lines they cannot parse: nothing read means not a log
            raise DecodeInputError(f"{log}: no CAN frames in it: not a {log.suffix} log")
        if tmp is not None and out is not None:
            os.replace(tmp, out)
    except DecodeInputError as exc:
        if tmp is not None:
            tmp.unlink(missing_ok=True)
        print(f"hil-run decode: error: {exc}", file=sys.stderr)
        return EXIT_INPUT
    except OSError as exc:
        if tmp is not None:
            tmp.unlink(missing_ok=True)
        where = exc.filename or out or log
        print(f"hil-run decode: error: {where}: {exc.strerror or exc}", file=sys.stderr)
        return EXIT_INPUT
    if not finalised:
        tail = f"; it ends in a torn object ({torn})" if torn else ""
        print(f"hil-run decode: note: {log} was not finalised (its writer stopped before "
              f"closing it){tail}; decoded the {counts.frames} frames it holds",
              file=sys.stderr)
    counts.report(sys.stderr)
    if out is not None:
        print(f"hil-run decode: wrote {out}", file=sys.stderr)
    return EXIT_OK


class _Stdout:
    """``sys.stdout`` as a context manager that does not close it."""

    def __enter__(self) -> IO[str]:
        return sys.stdout

    def __exit__(self, *_exc: Any) -> None:
        sys.stdout.flush()


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

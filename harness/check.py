"""``hil-run check``: validate board files without hardware, before they meet a board.

Each board file is loaded as a backend loads it: the schema (buses, devices, addresses,
``poll_hz``), every device's ``params`` against its driver's ``Params`` model, every
``[node.<n>.params]`` against the node's ``Config``, and its simulation overlay
(``sim/<board>.toml`` beside the file, else the packaged one) against the board's devices.
Nothing is opened.

* ``hil-run check --board FILE [--board FILE ...]``: those files;
* ``hil-run check --boards DIR``: the pod in DIR (its ``sim/pod.toml``, else the packaged one,
  names the board files), as ``hil-run --boards DIR`` would simulate it;
* ``hil-run check``: the packaged pod;
* ``hil-run check --params-reference``: print the Markdown reference of every driver's
  params, generated from the ``Params`` models (the tables in ``docs/boards.md``).

One line per board: ``OK <file>: ...``, or ``hil-run check: error: <file>: <field>: ...``.
Exit status 0 when every board is good, 2 when one is not (or for a bad flag).
"""

from __future__ import annotations

import argparse
import ast
import inspect
import sys
import textwrap
import types
import typing
from pathlib import Path
from typing import TYPE_CHECKING, Any

from harness.exits import EXIT_INPUT, EXIT_OK, OneLineParser

if TYPE_CHECKING:
    from boards.schema import BoardFile


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="hil-run check",
                description="Validate board files (schema, driver params, node params, "
                            "simulation overlays) without hardware. Exit 0 when all are good, "
                            "2 otherwise.")
    p.add_argument("--board", action="append", default=[], metavar="FILE",
                   help="a board file (repeatable)")
    p.add_argument("--boards", metavar="DIR",
                   help="every board file of the pod in DIR (DIR/sim/pod.toml, else the packaged "
                        "one, names them)")
    p.add_argument("--params-reference", action="store_true",
                   help="print the Markdown reference of every driver's params and exit")
    return p


# ------------------------------------------------------------------- params reference
def _field_comments(model: type) -> dict[str, str]:
    """The ``#:`` comment lines above each field of a model class, as Sphinx reads them; a
    field right below a commented one without a comment of its own shares that comment."""
    try:
        lines, _ = inspect.getsourcelines(model)
    except (OSError, TypeError):
        return {}
    src = textwrap.dedent("".join(lines))
    body = ast.parse(src).body[0]
    assert isinstance(body, ast.ClassDef)
    text = src.splitlines()
    out: dict[str, str] = {}
    prev_name, prev_end = None, -2
    for node in body.body:
        if not (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)):
            prev_name = None
            continue
        name, first = node.target.id, node.lineno - 1
        doc: list[str] = []
        i = first - 1
        while i >= 0 and text[i].strip().startswith("#:"):
            doc.insert(0, text[i].strip()[2:].strip())
            i -= 1
        if doc:
            out[name] = " ".join(doc)
        elif prev_name in out and prev_end == first - 1:
            out[name] = out[prev_name]
        prev_name, prev_end = name, (node.end_lineno or node.lineno) - 1
    return out


def _type_text(annotation: Any) -> str:
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if origin is typing.Literal:
        return r" \| ".join(f"`{a!r}`" if isinstance(a, str) else f"`{a}`" for a in args)
    if origin in (typing.Union, types.UnionType):
        kinds = [_type_text(a) for a in args if a is not type(None)]
        return r" \| ".join(kinds) + (r" \| none" if type(None) in args else "")
    if origin is tuple:
        return f"list of {_type_text(args[0])}" if args else "list"
    return getattr(annotation, "__name__", str(annotation))


_BOUNDS = {"gt": ">", "ge": "≥", "lt": "<", "le": "≤"}


def _range_text(metadata: list[Any]) -> str:
    parts = []
    for m in metadata:
        for attr, sign in _BOUNDS.items():
            value = getattr(m, attr, None)
            if value is not None:
                parts.append(f"{sign} {value:g}" if isinstance(value, float) else
                             f"{sign} {value}")
    return ", ".join(parts)


def _default_text(default: Any) -> str:
    if default is None:
        return "none"
    if isinstance(default, float):
        return f"`{default:g}`"
    return f"`{default!r}`" if isinstance(default, str) else f"`{default}`"


def params_reference() -> str:
    """Markdown: one table per driver (by ``compatible``) of its params, from the models."""
    from drivers.registry import driver_classes

    chunks = []
    for compatible, cls in sorted(driver_classes().items()):
        model = cls.Params
        module = cls.__module__.replace(".", "/") + ".py"
        comments = _field_comments(model)
        doc = " ".join((model.__doc__ or "").split())
        rows = ["| param | type | range | default | meaning |", "|---|---|---|---|---|"]
        for name, f in model.model_fields.items():
            meaning = comments.get(name, "").replace("|", "\\|")
            rows.append(f"| `{name}` | {_type_text(f.annotation)} | {_range_text(f.metadata)} "
                        f"| {_default_text(f.default)} | {meaning} |")
        chunks.append(f"### `{compatible}`\n\n`{cls.__name__}.Params` in `{module}`. "
                      f"{doc}\n\n" + "\n".join(rows) + "\n")
    return "\n".join(chunks)


def _describe(board: BoardFile, overlay_path: Path | None) -> str:
    params = sum(len(d.params) for d in board.devices)
    overlay = f"overlay {overlay_path}" if overlay_path is not None else "no overlay"
    return (f"board {board.board!r}, node(s) {', '.join(board.nodes)}, "
            f"{len(board.devices)} devices, {params} params set; {overlay}")


def check_boards(paths: list[Path], backend: str = "linux") -> list[tuple[bool, str]]:
    """(good, line) per board file: ``OK <file>: ...`` or the BoardFileError's line.
    ``backend`` "sim" also refuses a chip without a simulation model."""
    from boards.loader import check_board
    from boards.schema import BoardFileError

    out: list[tuple[bool, str]] = []
    for path in paths:
        try:
            board, overlay = check_board(path, backend)
        except BoardFileError as exc:
            out.append((False, str(exc)))
            continue
        out.append((True, f"OK {path}: {_describe(board, overlay)}"))
    return out


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(sys.argv[1:] if argv is None else argv)
    if args.params_reference:
        print(params_reference(), end="")
        return EXIT_OK
    from boards.loader import board_path, load_pod_layout
    from boards.schema import BoardFileError

    backend = "linux"
    paths = [Path(b) for b in args.board]
    if args.boards is not None or not paths:
        board_dir = Path(args.boards) if args.boards is not None else None
        if board_dir is not None and not board_dir.is_dir():
            print(f"hil-run check: error: --boards {board_dir}: no such directory",
                  file=sys.stderr)
            return EXIT_INPUT
        try:
            layout = load_pod_layout(board_dir)
        except BoardFileError as exc:
            print(f"hil-run check: error: {exc}", file=sys.stderr)
            return EXIT_INPUT
        paths += [board_path(name, board_dir) for name in layout.boards]
        backend = "sim"  # a pod directory is what the simulation runs
    status = EXIT_OK
    for good, line in check_boards(paths, backend):
        if good:
            print(line, flush=True)
        else:
            print(f"hil-run check: error: {line}", file=sys.stderr, flush=True)
            status = EXIT_INPUT
    return status


if __name__ == "__main__":
    sys.exit(main())

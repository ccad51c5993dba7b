"""``hil-run --backend linux``: one board's node(s) on the Linux backends."""

from __future__ import annotations

import argparse


def run_linux(args: argparse.Namespace) -> int:
    from firmware.cli.run import InputError

    try:
        import hal.linux.build  # noqa: F401
    except ImportError:
        raise InputError("the linux backend is not part of this build yet "
                         "(hal/linux lands with the Linux-backend issue)") from None
    from boards.loader import build_linux

    build_linux(args.board)
    return 0

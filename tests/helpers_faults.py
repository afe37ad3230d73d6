"""Fault injection shared by the tests: a file whose first write half-lands, then fails with ENOSPC;
the CLI run as a bad-input test sees it (exit status, argparse's usage errors included)."""

from __future__ import annotations

import errno


class DiskFullFile:
    """Stands in for the temporary file: half of the first write lands, then ENOSPC."""

    def __init__(self, real):
        self.real = real

    def write(self, data):
        self.real.write(data[: len(data) // 2])
        self.real.flush()
        raise OSError(errno.ENOSPC, "No space left on device")

    def __getattr__(self, name):
        return getattr(self.real, name)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.real.close()


def run_cli(argv: list[str]) -> int:
    """``algt ARGV``'s exit status, argparse's usage errors (SystemExit) included."""
    from algt.cli import main

    try:
        return main(argv)
    except SystemExit as exc:  # argparse usage errors
        return exc.code

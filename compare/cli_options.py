"""Option types and options that several ``twinslam`` subcommands share: the seed type,
``--overwrite`` and ``--progress`` / ``--no-progress``."""

from __future__ import annotations

import argparse


def seed(text: str) -> int:
    """A seed of numpy's generator: a whole number >= 0 (argparse turns the error into a usage
    line and exit code 2)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 0, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 0, got {value}")
    return value


def overwrite_option(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument("--overwrite", action="store_true", help=f"replace {what}")


def progress_option(p: argparse.ArgumentParser) -> None:
    g = p.add_mutually_exclusive_group()
    g.add_argument("--progress", dest="progress", action="store_true", default=None)
    g.add_argument("--no-progress", dest="progress", action="store_false")

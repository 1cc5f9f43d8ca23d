"""The ``twinslam`` command line: parses options and calls library functions, nothing else.

Commands::

    twinslam run (--world NAME | --config FILE | --bag PATH | --mrclam DIR... --robot N|all) ...
    twinslam simulate --world NAME [--seed N] [--out run.mcap] [--storage mcap|sqlite3]
    twinslam bag-info PATH
    twinslam calibrate --bag PATH --out robot.yaml [--wheel-units rev/s]
    twinslam demo [--out DIR]
    twinslam study STUDY.yaml [--scheduler ADDRESS] [--workers N] [--out DIR] [--resume]
    twinslam --version

Each command but ``bag-info`` is a module ``cli_<command>`` with ``add_parser`` and
``command``; this one holds the command table and :func:`main`.  Heavy libraries are imported
inside the commands, so ``--help`` stays fast.  Every error the
project raises on purpose (:class:`TwinslamError`) is printed as one line on stderr and gives
exit code 2; conflicting options are refused before any work starts.  Logging is configured
here and nowhere else.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence
from pathlib import Path

from twinslam.compare import (
    __version__,
    cli_ablation,
    cli_calibrate,
    cli_demo,
    cli_run,
    cli_simulate,
    cli_study,
)
from twinslam.compare.cli_options import progress_option, seed
from twinslam.frontend.errors import TwinslamError

log = logging.getLogger("twinslam")

EXIT_ERROR = 2


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="twinslam",
        description="Planar landmark SLAM: an EKF reference and a GTSAM factor graph on the same "
        "data, with side-by-side accuracy reports.",
    )
    parser.add_argument("--version", action="version", version=f"twinslam {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    cli_run.add_parser(sub)
    cli_simulate.add_parser(sub)
    cli_calibrate.add_parser(sub)
    info = sub.add_parser("bag-info", help="list a bag's topics and what the reader would use")
    info.add_argument("path", type=Path)
    cli_demo.add_parser(sub)
    cli_ablation.add_parser(sub, seed, progress_option)
    cli_study.add_parser(sub)
    return parser


def _configure_logging(verbose: int) -> None:
    level = logging.WARNING if verbose == 0 else logging.INFO if verbose == 1 else logging.DEBUG
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("twinslam: %(levelname)s: %(name)s: %(message)s"))
    root = logging.getLogger()
    root.handlers[:] = [handler]
    root.setLevel(level)
    for noisy in ("matplotlib", "PIL", "evo"):
        logging.getLogger(noisy).setLevel(max(level, logging.WARNING))


def cmd_bag_info(a: argparse.Namespace) -> int:
    from twinslam.frontend.sources.rosbag import bag_info

    print(bag_info(a.path))
    return 0


COMMANDS = {
    "run": cli_run.command,
    "simulate": cli_simulate.command,
    "bag-info": cmd_bag_info,
    "demo": cli_demo.command,
    "calibrate": cli_calibrate.command,
    "ablation": cli_ablation.command,
    "study": cli_study.command,
}


class _Terminated(BaseException):
    """SIGTERM, raised where the process is so that cleanup runs (``finally`` blocks)."""


def _on_sigterm(signum: int, frame: object) -> None:
    raise _Terminated


def main(argv: Sequence[str] | None = None) -> int:
    """The ``twinslam`` command.  Exit codes: 0 done, 2 an error (one line on stderr), 130
    interrupted (Ctrl-C), 143 terminated (SIGTERM); an interrupted or terminated run writes
    nothing and leaves an earlier result folder as it was."""
    import signal
    import threading

    parser = _parser()
    a = parser.parse_args(argv)
    if a.command is None:
        parser.print_help()
        return 0
    _configure_logging(a.verbose)
    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _on_sigterm) if main_thread else None
    try:
        return COMMANDS[a.command](a)
    except TwinslamError as exc:
        print(f"twinslam: error: {exc}", file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:
        print("twinslam: interrupted: nothing was written", file=sys.stderr)
        return 130
    except _Terminated:
        print("twinslam: terminated: nothing was written", file=sys.stderr)
        return 143
    except BrokenPipeError:  # output piped into a reader that stopped (e.g. `| head`)
        sys.stderr.close()
        return 0
    finally:
        if main_thread:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())

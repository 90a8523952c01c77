"""What every ``clothlift`` subcommand shares: `HelpFormatter` (every option's help names its default),
`run_command` (expected errors as one ``PROG: error: ...`` line and exit status 2, tracebacks only for bugs or
with ``--debug``) and the option types and options several subcommands take.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
from pathlib import Path

_STATES_DEFAULT = re.compile(r"[\[(]default[: ]", re.IGNORECASE)


class HelpFormatter(argparse.RawDescriptionHelpFormatter, argparse.ArgumentDefaultsHelpFormatter):
    """Appends ``(default: X)`` to the help of every option that takes a value, unless the help states its
    default itself (``[default: ...]`` or ``(default: ...)``, e.g. where None stands for "all"), the option is
    required, or its default is None; flags (``store_true``) show none. Descriptions keep their line breaks."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if (_STATES_DEFAULT.search(text) or action.required or not action.option_strings or action.nargs == 0
                or action.default is None or action.default is argparse.SUPPRESS):
            return text
        return f"{text} (default: %(default)s)"


def debug_requested(args: argparse.Namespace | None = None) -> bool:
    """``--debug`` was given or the environment sets ``CLOTHLIFT_DEBUG`` (to anything but 0/false/no)."""
    if args is not None and getattr(args, "debug", False):
        return True
    return os.environ.get("CLOTHLIFT_DEBUG", "").strip().lower() not in ("", "0", "false", "no")


_PROJECT = Path(__file__).resolve().parents[2]
_PROJECT_PACKAGES = tuple(str(_PROJECT / name) + os.sep for name in ("cloth_env", "estimator", "clothlift"))


def _raised_by_project(err: BaseException) -> bool:
    """Whether ``err`` was raised in clothlift's own code (a deliberate ``raise ValueError("...")`` that says
    what is wrong), not deep inside numpy, torch or the standard library (a bug)."""
    tb = err.__traceback__
    if tb is None:
        return False
    while tb.tb_next is not None:
        tb = tb.tb_next
    return os.path.realpath(tb.tb_frame.f_code.co_filename).startswith(_PROJECT_PACKAGES)


def expected_error(err: BaseException) -> bool:
    """An error of the user's input or machine, not a bug: a bad or missing dataset (`DatasetError`) or
    checkpoint (`CheckpointError`), a missing or existing path (`FileNotFoundError`, `FileExistsError`, ...),
    no OpenGL for rendering (`RenderBackendError`), or a ``ValueError`` that clothlift raised about an argument.
    """
    if isinstance(err, (FileNotFoundError, FileExistsError, IsADirectoryError, NotADirectoryError, PermissionError)):
        return True
    for module, name in (("clothlift.core.storage", "DatasetError"), ("estimator.network.checkpoint",
                         "CheckpointError"), ("cloth_env.sim.gl_backend", "RenderBackendError"),
                         ("cloth_env.data.ray_pool", "RayUnavailableError")):
        loaded = sys.modules.get(module)  # not imported: err cannot be one of its errors (and torch stays unloaded)
        if loaded is not None and isinstance(err, getattr(loaded, name)):
            return True
    return isinstance(err, ValueError) and _raised_by_project(err)


def error_message(err: BaseException) -> str:
    """``err`` as one line."""
    if isinstance(err, OSError) and err.filename is not None and err.strerror:
        text = f"{err.strerror}: {err.filename}"
    else:
        text = str(err)
    return " ".join(text.split()) or type(err).__name__


def run_command(parser: argparse.ArgumentParser, argv: list[str] | None = None) -> int:
    """Parse ``argv`` and run the subcommand's ``func``; return the exit status.

    Expected errors (`expected_error`) print one line ``PROG: error: MESSAGE`` on stderr and return 2, like
    argparse's own usage errors; Ctrl-C prints ``PROG: interrupted`` and returns 130. Any other exception is
    a bug and keeps its traceback. ``--debug`` or ``CLOTHLIFT_DEBUG=1`` shows the traceback of every error.
    """
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        if debug_requested(args):
            raise
        print(f"{parser.prog}: interrupted", file=sys.stderr)
        return 130
    except Exception as err:  # re-raised unless expected
        if debug_requested(args) or not expected_error(err):
            raise
        print(f"{parser.prog}: error: {error_message(err)}", file=sys.stderr)
        return 2


def add_debug_option(parser: argparse.ArgumentParser, top_level: bool = False) -> None:
    """``--debug``: on the top-level parser, and on each subcommand (so it may follow the subcommand too)."""
    parser.add_argument("--debug", action="store_true", default=False if top_level else argparse.SUPPRESS,
                        help="show the full traceback of an error (also: environment CLOTHLIFT_DEBUG=1)")


def json_object(text: str) -> str:
    """argparse type of ``--env-kwargs``: a JSON object (checked here, so a typo is a usage error, not a traceback)."""
    try:
        value = json.loads(text)
    except json.JSONDecodeError as err:
        raise argparse.ArgumentTypeError(f"not JSON ({err}): {text!r}") from err
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(f"expects a JSON object such as '{{\"height_cap\": 0.4}}', got {text!r}")
    return text


def worker_count(args: argparse.Namespace) -> int:
    """``--workers``, or without it every core for a local Ray instance (``--ray``) and 1 otherwise."""
    if args.workers is not None:
        return int(args.workers)
    return (os.cpu_count() or 1) if getattr(args, "ray", None) == "local" else 1


def add_ray_option(parser: argparse.ArgumentParser) -> None:
    """Add ``--ray [ADDRESS]`` to a ``generate`` or ``collect`` argument parser (``args.ray``: the address,
    ``"local"`` without one, None without the option)."""
    parser.add_argument("--ray", nargs="?", const="local", default=None, metavar="ADDRESS",
                        help="one Ray task per shard: without ADDRESS on a local Ray instance of --workers CPUs "
                             "(every core of the machine without --workers), "
                             "with it on that cluster, e.g. auto or ray://HOST:10001 (needs pip install "
                             "'clothlift[ray]') [default: local worker processes]")

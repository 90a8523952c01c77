"""``clothlift``: generate and inspect cloth data, train and evaluate the estimator, run the tasks, benchmark,
demo.

One module a group of subcommands (`data`, `train`, `tasks`, `predict`), their shared plumbing in `common`. Every
handler imports its heavy modules (MuJoCo, torch) lazily, so ``clothlift --help`` is fast. Expected errors (a
missing or corrupt dataset or checkpoint, a bad argument) print one ``clothlift: error: ...`` line and exit with
status 2; ``--debug`` (or ``CLOTHLIFT_DEBUG=1``) shows their traceback (`clothlift.cli.common.run_command`).
"""

from __future__ import annotations

import argparse

from clothlift.cli import data, predict, tasks, train
from clothlift.cli.common import HelpFormatter, add_debug_option, run_command


def build_parser() -> argparse.ArgumentParser:
    """The ``clothlift`` argument parser with every subcommand."""
    parser = argparse.ArgumentParser(prog="clothlift", description=__doc__.splitlines()[0],
                                     formatter_class=HelpFormatter)
    add_debug_option(parser, top_level=True)
    sub = parser.add_subparsers(dest="command", required=True)
    data.add_subcommands(sub)
    train.add_subcommands(sub)
    tasks.add_subcommands(sub)
    predict.add_subcommands(sub)
    for command in sub.choices.values():  # every subcommand: defaults in its help, --debug after it too
        command.formatter_class = HelpFormatter
        add_debug_option(command)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``clothlift ARGV``; return the exit status (2 for an expected error, see the module docstring)."""
    return run_command(build_parser(), argv)

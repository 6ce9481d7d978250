"""The ``primal`` command: one subcommand per module, each with ``add_arguments(p)`` and ``run(args)``.

Bad input (an :class:`~primal.errors.InputError`, or a malformed option)
prints one line on stderr and exits 2.
"""

from __future__ import annotations

import argparse
import sys

from .errors import InputError


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):
        # argparse prints its usage block too; keep bad input to one line.
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    from . import evaluate, solve
    from .lifelong import command as lifelong
    from .training import command as train
    from .training import rerun_curves

    parser = _Parser(prog="primal", description="PRIMAL fleet: plan, train and evaluate multi-agent paths.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("solve", help="plan one MovingAI instance and write PLAN.json")
    solve.add_arguments(p)
    p.set_defaults(run=solve.run)

    p = sub.add_parser("lifelong", help="run a team for a fixed number of steps, a new goal on every arrival")
    lifelong.add_arguments(p)
    p.set_defaults(run=lifelong.run)

    p = sub.add_parser("train", help="train (or resume training) the PRIMAL policy from a config file")
    train.add_arguments(p)
    p.set_defaults(run=train.run)

    p = sub.add_parser("curves", help="training runs' curves, evaluations and network health in Rerun, runs overlaid")
    rerun_curves.add_arguments(p)
    p.set_defaults(run=rerun_curves.run)

    p = sub.add_parser(
        "eval", help="the paper's evaluation study: success rates of PRIMAL and the planners per world cell"
    )
    evaluate.add_arguments(p)
    p.set_defaults(run=evaluate.run)

    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.run(args) or 0)
    except InputError as e:
        print(str(e), file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())

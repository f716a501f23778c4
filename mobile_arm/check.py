"""`mobile-arm check`: load the model, run a filter step, print kinematics and timing."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("check", help="load the robot model, run one filter step, print timing")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    print("mobile-arm check: model not built yet")
    return 0

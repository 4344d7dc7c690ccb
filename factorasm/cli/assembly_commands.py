"""Commands on the assembly algebra: ``demo``, ``states``, ``labels``."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from factorasm.cli import options
from factorasm.text import counted


def add_commands(commands: argparse._SubParsersAction) -> None:
    """Declare ``demo``, ``states`` and ``labels`` on the subcommand table ``commands``."""
    demo = commands.add_parser("demo", help="tour the assembly algebra on the chair model")
    options.model_argument(demo, default="ikea_chair")
    demo.set_defaults(run=_demo)

    states = commands.add_parser("states", help="enumerate the states reachable from the empty state")
    options.model_argument(states)
    states.add_argument("--max-states", type=options.count, default=None, help="stop after this many states")
    states.add_argument("--max-actions", type=options.count, default=None, help="only states within this many actions")
    options.json_option(states)
    states.set_defaults(run=_states)

    labels = commands.add_parser("labels", help="replay a labels.csv file on a model")
    options.model_argument(labels)
    labels.add_argument("labels", type=Path, help="a labels.csv file (the dataset format's label table)")
    labels.set_defaults(run=_labels)


def _demo(args: argparse.Namespace) -> int:
    from factorasm.experiments.tour import algebra_tour

    print("\n".join(algebra_tour(args.model)))
    return 0


def _states(args: argparse.Namespace) -> int:
    from factorasm.experiments.tour import reachable_summary

    result = reachable_summary(args.model, args.max_states, args.max_actions)
    print(json.dumps(result, indent=1) if args.json else
          f"{counted(result['states'], 'state')} ({result['seconds']:.1f} s); by joints {result['by_joint_count']}")
    return 0


def _labels(args: argparse.Namespace) -> int:
    from factorasm.experiments.dataset_reports import replay_labels

    print("\n".join(replay_labels(args.model, args.labels)))
    return 0

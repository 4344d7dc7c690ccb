"""The options several commands share, each declared once, and the value types they parse.

A default shown in ``--help`` is written as the user would type it (:func:`typed`:
``0.002,0.005,...`` for a tuple of weights, ``1000x30x30,...`` for sizes) and read from the
library's own constant (:class:`Library`), so the help and the library never disagree. The
constant is read when it is needed (help printed, or the command run), so building the parser
imports none of the heavy modules (torch, GTSAM) behind it.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import time
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path

from factorasm.assembly.modelfile import builtin_model_names
from factorasm.errors import FactorasmError

Parser = argparse.ArgumentParser


def typed(value: object) -> str:
    """``value`` as a user types it on the command line: sequences comma-separated (tuples of
    sizes joined by ``x``), mappings as ``NAME=VALUES`` items, numbers in their shortest form
    (``1`` for ``1.0``)."""
    if isinstance(value, Mapping):
        return " ".join(f"{name}={typed(v)}" for name, v in value.items())
    if isinstance(value, (tuple, list)):
        return ",".join("x".join(map(typed, v)) if isinstance(v, (tuple, list)) else typed(v) for v in value)
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


class Library:
    """A library value, read on first use: an option's default (shown by ``%(default)s`` as
    :func:`typed` writes it; :func:`resolve_defaults` puts the value itself in the parsed
    arguments) or its choices (``in`` and iteration read it). ``attribute`` reads a field of
    the named object (a dataclass's default)."""

    def __init__(self, module: str, name: str, attribute: str | None = None) -> None:
        self.module, self.name, self.attribute = module, name, attribute

    def value(self) -> object:
        found = getattr(importlib.import_module(self.module), self.name)
        return found if self.attribute is None else getattr(found, self.attribute)

    def __str__(self) -> str:
        return typed(self.value())

    def __iter__(self) -> Iterator[object]:
        return iter(self.value())

    def __contains__(self, item: object) -> bool:
        return item in self.value()


def resolve_defaults(args: argparse.Namespace) -> argparse.Namespace:
    """``args`` with every :class:`Library` default left by the parser replaced by its value."""
    for name, value in list(vars(args).items()):
        if isinstance(value, Library):
            setattr(args, name, value.value())
    return args


def shipped_models() -> str:
    """The shipped models' names, from the shipped models folder: ``duplo, duplo_blocks, ikea_chair``."""
    return ", ".join(builtin_model_names())


def progress(message: str) -> None:
    """A runner's progress line, timed, on stderr (stdout keeps the results)."""
    print(f"[{time.strftime('%H:%M:%S')}] {message}", file=sys.stderr, flush=True)


def knobs(texts: Sequence[str], option: str = "--knob", form: str = "NAME=VALUE") -> dict[str, str]:
    """``["dropout=0.3", ...]`` -> ``{"dropout": "0.3", ...}``; a :class:`FactorasmError` for
    an item without ``=`` (saying that ``option`` takes ``form``)."""
    parsed = {}
    for text in texts:
        name, sep, value = text.partition("=")
        if not sep:
            raise FactorasmError(f"{option} takes {form}, got {text!r}")
        parsed[name.strip()] = value.strip()
    return parsed


# ------------------------------------------------------------------------------ value types
def count(text: str) -> int:
    """An integer >= 0."""
    value = _integer(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text!r}")
    return value


def sizes(text: str) -> tuple[int, ...]:
    """'25,50,100' -> (25, 50, 100); '' -> ()."""
    return tuple(_integer(part) for part in text.split(",") if part.strip())


def names(text: str) -> tuple[str, ...]:
    """'a,b' -> ('a', 'b'): comma-separated names, blanks dropped."""
    return tuple(part.strip() for part in text.split(",") if part.strip())


def seeds(text: str) -> tuple[int, ...]:
    """'0,1,2' -> (0, 1, 2): distinct seeds >= 0."""
    values = sizes(text)
    if any(seed < 0 for seed in values) or len(set(values)) != len(values):
        raise argparse.ArgumentTypeError(f"expected distinct comma-separated seeds >= 0, got {text!r}")
    return values


def shapes(text: str) -> tuple[tuple[int, int, int], ...]:
    """'1000x30x30,300x100x100' -> ((1000, 30, 30), (300, 100, 100)); '' -> ()."""
    try:
        parsed = tuple(tuple(int(v) for v in part.lower().split("x")) for part in text.split(",") if part.strip())
    except ValueError as error:
        raise argparse.ArgumentTypeError(f"expected comma-separated TxSxD sizes, got {text!r}") from error
    if any(len(shape) != 3 or min(shape) < 1 for shape in parsed):
        raise argparse.ArgumentTypeError(f"expected comma-separated TxSxD sizes of positive integers, got {text!r}")
    return parsed


def folds(text: str) -> str | int:
    """'loo', or an integer k >= 2."""
    if text.strip().lower() == "loo":
        return "loo"
    try:
        k = int(text)
    except ValueError:
        k = 0
    if k < 2:
        raise argparse.ArgumentTypeError(f"expected 'loo' or an integer >= 2, got {text!r}")
    return k


def weights(text: str) -> tuple[float, ...]:
    """'0.01,0.1,1' -> (0.01, 0.1, 1.0): finite weights > 0."""
    try:
        values = tuple(float(part) for part in text.split(",") if part.strip())
    except ValueError as error:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from error
    if not values or any(not w > 0 or w == float("inf") for w in values):
        raise argparse.ArgumentTypeError(f"expected comma-separated finite weights > 0, got {text!r}")
    return values


def _integer(text: str) -> int:
    try:
        return int(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from error


# ------------------------------------------------------------------------------ options
def model_argument(parser: Parser, default: str | None = None) -> None:
    """The positional model: a model file, or a shipped model's name (optional with a default)."""
    what = f"model file whose [factors.NAME] tables define the factors, or a shipped model's name ({shipped_models()})"
    if default is None:
        parser.add_argument("model", type=Path, help=what)
    else:
        parser.add_argument("model", type=Path, nargs="?", default=Path(default), help=f"{what}; default {default}")


def model_option(parser: Parser, default: str | None) -> None:
    """``--model``: a model file or a shipped model's name."""
    shown = f"default {default}" if default is not None else "default: the dataset manifest's"
    parser.add_argument("--model", type=Path, default=None if default is None else Path(default),
                        help=f"model file or a shipped model's name ({shipped_models()}); {shown}")


def data_argument(parser: Parser, what: str = "dataset folder") -> None:
    parser.add_argument("data", type=Path, help=what)


def data_option(parser: Parser, help: str, required: bool = False) -> None:
    """``--data``: a dataset folder (optional where a synthetic twin stands in)."""
    parser.add_argument("--data", type=Path, required=required, default=None, help=help)


def out_option(parser: Parser, help: str, required: bool = False, default: Path | None = None) -> None:
    """``--out``: the folder (or file) a command writes."""
    parser.add_argument("--out", type=Path, required=required, default=default, help=help)


def folder_rule_options(parser: Parser, resume: bool = False, folder: str = "--out") -> None:
    """``--overwrite`` and, where the command can finish an earlier run, ``--resume``
    (:func:`~factorasm.experiments.run_folders.claim_folder`: without either, ``folder`` must be
    fresh: missing or empty)."""
    parser.add_argument("--overwrite", action="store_true",
                        help=f"replace an existing {folder} folder (only one that holds factorasm output)")
    if resume:
        parser.add_argument("--resume", action="store_true",
                            help=f"finish the run in {folder}, keeping what it finished (the same settings only)")


def workers_option(parser: Parser, default: int | None = 2, what: str = "worker processes") -> None:
    shown = "one per core" if default is None else f"{default}{'; 1: in process' if default == 2 else ''}"
    parser.add_argument("--workers", type=int, default=default, help=f"{what} (default {shown})")


def json_option(parser: Parser) -> None:
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def seed_option(parser: Parser, what: str = "seed of the synthetic twin") -> None:
    parser.add_argument("--seed", type=int, default=0, help=f"{what} (default %(default)s)")


def cache_option(parser: Parser) -> None:
    parser.add_argument("--cache", type=Path, default=None,
                        help="where twins are cached (default $FACTORASM_CACHE or ~/.cache/factorasm)")


def knob_option(parser: Parser, what: str) -> None:
    parser.add_argument("--knob", action="append", default=[], metavar="NAME=VALUE", help=f"{what} (repeatable)")


def factor_option(parser: Parser) -> None:
    parser.add_argument("--factor", default=None, help="factor to score with (default: the model file's first)")


def plugin_option(parser: Parser) -> None:
    parser.add_argument("--plugin", action="append", default=[], metavar="PATH_OR_MODULE",
                        help="a .py file, or a module (found in the current folder too), whose import registers "
                             "factors (repeatable)")


def folds_option(parser: Parser) -> None:
    parser.add_argument("--folds", type=folds, default="loo",
                        help="'loo' (leave one video out, default) or a number k >= 2 of round-robin folds")


def fold_options(parser: Parser) -> None:
    """What a fold fits, shared by crossval, decode and fit; defaults are :class:`FoldSettings`'."""
    protocol = "factorasm.pipelines.protocol"

    def setting(name: str) -> Library:
        return Library(protocol, "FoldSettings", name)

    parser.add_argument("--vocabulary", choices=["closed", "open"], default=setting("vocabulary"),
                        help="closed: states of the training labels (the paper); open: every reachable state "
                             "(default %(default)s)")
    parser.add_argument("--framewise", action="store_true", help="decode by framewise argmax (no sequence model)")
    parser.add_argument("--outlier-nats", type=float, default=setting("outlier_nats"),
                        help="most a frame can cost a state, in nats (default %(default)s; inf: no floor)")
    parser.add_argument("--w-obs-grid", type=weights, default=Library(protocol, "W_OBS_GRID"), metavar="W1,W2,...",
                        help="segment-level observation weights w_obs tried, comma-separated (default %(default)s)")
    parser.add_argument("--end-states", choices=["counted", "any"], default=setting("end_states"),
                        help="counted: recordings end where the training videos ended (the paper's); any: a "
                             "recording may stop mid-assembly (default %(default)s)")


def fold_settings(args: argparse.Namespace):  # -> FoldSettings
    """The :class:`~factorasm.pipelines.protocol.FoldSettings` the :func:`fold_options` give
    (``args`` with its defaults resolved, :func:`resolve_defaults`)."""
    from factorasm.pipelines.protocol import FoldSettings

    try:
        return FoldSettings(vocabulary=args.vocabulary, sequence_model=not args.framewise,
                            outlier_nats=args.outlier_nats, w_obs_grid=tuple(args.w_obs_grid),
                            end_states=args.end_states)
    except ValueError as error:
        raise FactorasmError(str(error)) from None

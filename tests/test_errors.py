"""Every library error crosses a process boundary intact: a worker's error reaches the caller
as the same type, message and fields (an error that does not unpickle breaks a process pool
with an unrelated message instead).

The round trips use a plain pickler: ``distributed`` registers tblib's reducer in ``copyreg`` for
every exception class defined when it is imported, which would unpickle even an error with no
``__reduce__`` of its own, so the order tests ran in would decide the result."""

from __future__ import annotations

import importlib
import io
import pickle
from pathlib import Path

import factorasm.errors as errors
from factorasm.geometry.formats.ldraw import LDrawFormatError, LDrawMissingFileError
from factorasm.pipelines.files import UnknownKindError


def _instances():
    yield errors.ModelFileError("models/m.toml", "factors.x.weight", "must be > 0")
    yield errors.FileFormatError("labels.csv", 3, "start", "not a number")
    yield errors.UnknownPartError("leg", "chair", iter(["seat", "back"]))
    yield errors.UnknownContactError("leg", "c9", iter(["c1", "c2"]))
    yield errors.FactorConfigError("weight must be > 0", "weight")
    yield errors.FactorasmError("plain")
    yield UnknownKindError(Path("pipeline.json"), "transformer")
    yield LDrawFormatError("brick.dat", 4, "bad colour")
    yield LDrawMissingFileError("stud.dat", "brick.dat", 7, [Path("/p"), Path("/q")])


def _plain_round_trip(error: BaseException) -> BaseException:
    """Pickle with an empty dispatch table (no ``copyreg`` reducers) and load it back."""
    buffer = io.BytesIO()
    pickler = pickle.Pickler(buffer)
    pickler.dispatch_table = {}
    pickler.dump(error)
    return pickle.loads(buffer.getvalue())


def test_errors_with_their_own_arguments_pickle_to_the_same_error():
    for error in _instances():
        back = _plain_round_trip(error)
        assert type(back) is type(error) and str(back) == str(error) and vars(back) == vars(error)


def _subclasses(cls):
    for sub in cls.__subclasses__():
        yield sub
        yield from _subclasses(sub)


def test_every_error_class_with_its_own_init_is_covered():
    """Every FactorasmError subclass anywhere in the library (all modules imported) that takes
    other arguments than its message is among the instances above."""
    import pkgutil

    import factorasm

    for module in pkgutil.walk_packages(factorasm.__path__, "factorasm."):
        if not module.name.startswith("factorasm._"):
            importlib.import_module(module.name)
    covered = {type(e) for e in _instances()}
    own_init = {cls for cls in _subclasses(errors.FactorasmError)
                if cls.__module__.startswith("factorasm") and "__init__" in vars(cls)}
    assert own_init <= covered, sorted(c.__name__ for c in own_init - covered)


class Bare(Exception):
    """What ModelFileError was: a custom ``__init__`` and no ``__reduce__``."""

    def __init__(self, path, key):
        super().__init__(f"{path}: {key}")


def test_the_control_an_error_without_its_arguments_does_not_unpickle():
    import distributed.utils  # noqa: F401  registers tblib's reducers, as in a full test run

    try:
        _plain_round_trip(Bare("p", "k"))
    except TypeError:
        return
    raise AssertionError("the control unpickled; the test above proves nothing")

"""Training the connection classifier (the paper's Sec. V-B, "Connection classification").

The paper trains with cross-entropy, Adam at learning rate 1e-3, for 15 epochs, and keeps the
epoch whose model has the highest F1 of the connected class on a validation part held out of
the training fold (25 % of its videos). Here, per epoch (:func:`train_classifier`):

- every training video contributes ``pairs_per_epoch`` of its pairs, drawn afresh each epoch by
  the seeded generator (all pairs where ``None``); a batch holds ``batch_pairs`` whole pair
  sequences, zero-padded to the longest, the padding masked out of every layer (``inside`` of
  :class:`~factorasm.factors.imu.tcn.ConnectionTcn`, so a sequence's outputs are those it has
  alone) and, with the invalid samples, out of the loss ``- sum_valid log p(c | x) / #valid``;
- batches are cut from pools of ``length_pool`` batches' worth of the epoch's shuffled pairs,
  each pool sorted by length, and run in shuffled order (bucketing by length, as sequence
  models commonly batch): video lengths on the blocks twin vary from 1 to 7 minutes, so random
  batches of 16 are about 45 % padding, pools of 8 batches about 14 %, and random batches'
  training pass took 1.15x and 1.43x as long in two runs of ``factorasm bench imu``
  (``length_pool = 1`` is random batching);
- the validation F1 is pooled over the valid samples of ``validation_pairs`` pairs of each
  validation video, drawn once.

Sub-sampling pairs is the one departure from the paper, for time: all 28 pairs of 145
two-minute videos at 10 Hz are 5.8 million pair-samples, a minute and more per epoch on two
cores; the measured cost is in ``factorasm bench imu``. After selection, the Platt scaling of
the logits (:func:`~factorasm.factors.imu.classifier.fit_calibration`) is fitted on every valid
sample of every validation pair. The history records, per epoch, the training loss, the
validation F1 and the seconds of the training and validation passes. Everything random
(initial weights, dropout, pair draws, batches) follows ``seed``; training never reads a video
it is not given.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass

import numpy as np
import torch
from numpy.typing import NDArray
from tqdm import tqdm

from factorasm.factors.imu.classifier import ConnectionClassifier, fit_calibration
from factorasm.factors.imu.connections import connection_metrics
from factorasm.factors.imu.features import FeatureSpec, LabelledPairs, PairFeatures
from factorasm.factors.imu.signals import ImuSignalError
from factorasm.factors.imu.tcn import ConnectionTcn, TcnConfig


@dataclass(frozen=True)
class TrainSettings:
    """The paper's optimisation (``epochs``, ``learning_rate``) and this library's sampling."""

    epochs: int = 15
    learning_rate: float = 1e-3
    batch_pairs: int = 16
    pairs_per_epoch: int | None = 4
    validation_pairs: int | None = 8
    length_pool: int = 8

    @classmethod
    def from_mapping(cls, values: Mapping[str, object]) -> TrainSettings:
        """From a model file's ``[factors.imu_connection.classifier.training]`` table; an unknown
        key is an :class:`ImuSignalError` naming it and the valid ones."""
        known = sorted(cls.__dataclass_fields__)
        unknown = sorted(set(values) - set(known))
        if unknown:
            raise ImuSignalError(f"training has no setting {unknown[0]!r}; settings: {', '.join(known)}")
        return cls(**values)

    def __post_init__(self) -> None:
        for name in ("epochs", "batch_pairs", "pairs_per_epoch", "validation_pairs", "length_pool"):
            value = getattr(self, name)
            if value is None and name in ("pairs_per_epoch", "validation_pairs"):
                continue
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ImuSignalError(f"training {name} must be an integer >= 1, got {value!r}")
        if isinstance(self.learning_rate, bool) or not isinstance(self.learning_rate, (int, float)) \
                or not (np.isfinite(self.learning_rate) and self.learning_rate > 0):
            raise ImuSignalError(f"training learning_rate must be a finite number > 0, got {self.learning_rate!r}")


def train_classifier(train: Sequence[LabelledPairs], validation: Sequence[LabelledPairs], parts: Sequence[str],
                     features: FeatureSpec, config: TcnConfig | None = None, settings: TrainSettings | None = None,
                     seed: int = 0, device: str = "cpu", progress: bool = True) -> ConnectionClassifier:
    """A classifier trained on ``train``, chosen and calibrated on ``validation`` (module
    docstring). Neither may be empty."""
    config = config or TcnConfig(inputs=features.channels)
    settings = settings or TrainSettings()
    if config.inputs != features.channels:
        raise ImuSignalError(f"the TCN reads {config.inputs} channels, {features.inputs!r} inputs have {features.channels}")
    if not train or not validation:
        raise ImuSignalError(f"training needs training and validation videos, got {len(train)} and {len(validation)}")
    check_device(device)
    rng = np.random.default_rng(seed)
    torch.manual_seed(seed)
    network = ConnectionTcn(config).to(device)
    optimiser = torch.optim.Adam(network.parameters(), lr=settings.learning_rate)
    held = [(video, _draw(rng, len(video.features.pairs), settings.validation_pairs)) for video in validation]
    best, history = (-1.0, 0, copy.deepcopy(network.state_dict())), []
    bar = tqdm(range(settings.epochs), desc="training the connection TCN", unit="epoch", disable=not progress)
    for epoch in bar:
        began = time.perf_counter()
        network.train()
        chosen = [(video, p) for video in train for p in _draw(rng, len(video.features.pairs), settings.pairs_per_epoch)]
        lengths = np.array([video.features.inputs.shape[2] for video, _ in chosen])
        total, count = 0.0, 0
        for batch in length_batches(rng, lengths, settings.batch_pairs, settings.length_pool):
            x, y, inside, mask = _batch([chosen[k] for k in batch], device)
            if not mask.any():
                continue
            loss = torch.nn.functional.cross_entropy(network(x, inside), y, reduction="none")[mask].mean()
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            total, count = total + loss.item() * int(mask.sum()), count + int(mask.sum())
        trained = time.perf_counter()
        f1 = _validation_f1(ConnectionClassifier(network, features, tuple(parts)), held)
        history.append({"epoch": epoch + 1, "train_loss": total / max(count, 1), "validation_f1": f1,
                        "train_s": trained - began, "validation_s": time.perf_counter() - trained})
        bar.set_postfix(loss=f"{total / max(count, 1):.3f}", val_f1=f"{f1:.1f}")
        if f1 > best[0]:
            best = (f1, epoch + 1, copy.deepcopy(network.state_dict()))
    network.load_state_dict(best[2])
    classifier = ConnectionClassifier(network, features, tuple(parts))
    logits, truth = _held_logits(classifier, [(video, np.arange(len(video.features.pairs))) for video in validation])
    calibration = fit_calibration(logits, truth)
    training = {"seed": seed, "settings": asdict(settings), "chosen_epoch": best[1], "validation_f1": best[0],
                "history": history, "train_videos": [v.name for v in train],
                "validation_videos": [v.name for v in validation], "device": device}
    return ConnectionClassifier(network, features, tuple(parts), calibration, training)


def check_device(device: str) -> torch.device:
    """``device`` as a torch device this process can use; else an :class:`ImuSignalError` saying
    why and which devices are here ("cpu", and "cuda" / "cuda:K" where torch sees a GPU)."""
    here = ["cpu"] + ([f"cuda:{k}" for k in range(torch.cuda.device_count())] if torch.cuda.is_available() else [])
    try:
        chosen = torch.device(device)
    except (RuntimeError, TypeError) as error:
        raise ImuSignalError(f"device {device!r} is not a torch device ({error}); devices here: {', '.join(here)}") from None
    if chosen.type == "cuda" and not torch.cuda.is_available():
        raise ImuSignalError(f"device {device!r}: torch sees no CUDA device here; devices here: {', '.join(here)}")
    if chosen.type == "cuda" and chosen.index is not None and chosen.index >= torch.cuda.device_count():
        raise ImuSignalError(f"device {device!r}: there are {torch.cuda.device_count()} CUDA devices; "
                             f"devices here: {', '.join(here)}")
    if chosen.type not in ("cpu", "cuda"):
        raise ImuSignalError(f"device {device!r}: only cpu and cuda are supported; devices here: {', '.join(here)}")
    return chosen


def _draw(rng: np.random.Generator, total: int, wanted: int | None) -> NDArray[np.intp]:
    """``wanted`` of ``range(total)`` without replacement, sorted (all where ``None`` or more)."""
    if wanted is None or wanted >= total:
        return np.arange(total)
    return np.sort(rng.choice(total, size=wanted, replace=False))


def length_batches(rng: np.random.Generator, lengths: NDArray[np.integer], size: int, pool: int
                   ) -> list[NDArray[np.intp]]:
    """Batches of indices into ``lengths`` (N,): a seeded shuffle cut into pools of
    ``size * pool`` items, each pool sorted by length (stably) and cut into batches of ``size``,
    the batches then shuffled. Every index appears in exactly one batch."""
    shuffled = rng.permutation(len(lengths))
    batches = []
    for start in range(0, len(shuffled), size * pool):
        chunk = shuffled[start: start + size * pool]
        chunk = chunk[np.argsort(lengths[chunk], kind="stable")]
        batches.extend(chunk[k: k + size] for k in range(0, len(chunk), size))
    return [batches[k] for k in rng.permutation(len(batches))]


def _batch(items: Sequence[tuple[LabelledPairs, int]], device: str
           ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Inputs (B, C, G_max), truth (B, G_max), each sequence's extent ``inside`` (B, G_max) and
    the loss mask (B, G_max: inside and valid), zero-padded to the longest."""
    length = max(video.features.inputs.shape[2] for video, _ in items)
    channels = items[0][0].features.inputs.shape[1]
    x = np.zeros((len(items), channels, length), dtype=np.float32)
    y = np.zeros((len(items), length), dtype=np.int64)
    inside = np.zeros((len(items), length), dtype=bool)
    mask = np.zeros((len(items), length), dtype=bool)
    for b, (video, p) in enumerate(items):
        g = video.features.inputs.shape[2]
        x[b, :, :g], y[b, :g], mask[b, :g] = video.features.inputs[p], video.truth[p], video.features.valid[p]
        inside[b, :g] = True
    return tuple(torch.from_numpy(a).to(device) for a in (x, y, inside, mask))


def _held_logits(classifier: ConnectionClassifier, held: Sequence[tuple[LabelledPairs, NDArray[np.intp]]]
                 ) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """The logits and truth of the valid samples of the chosen pairs, concatenated."""
    logits, truth = [], []
    for video, chosen in held:
        subset = PairFeatures(tuple(video.features.pairs[p] for p in chosen), video.features.times,
                              video.features.inputs[chosen], video.features.valid[chosen])
        z, valid = classifier.logits(subset), subset.valid
        logits.append(z[valid])
        truth.append(video.truth[chosen][valid])
    return np.concatenate(logits), np.concatenate(truth)


def _validation_f1(classifier: ConnectionClassifier, held: Sequence[tuple[LabelledPairs, NDArray[np.intp]]]) -> float:
    """F1 (per cent) of the connected class over the held pairs' valid samples (0 if undefined)."""
    logits, truth = _held_logits(classifier, held)
    f1 = connection_metrics(logits > 0, truth)["f1"]
    return float(f1) if np.isfinite(f1) else 0.0

"""The connection classifier (factorasm.factors.imu: tcn, features, classifier, training, factor):
the network's receptive field and shapes, checkpoints that reload to identical outputs and refuse
what they are not, rigid-link inputs, training that learns clean signals, and the imu_connection
factor's sign and per-partition evaluation."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from factorasm.assembly import AssemblyState, load_model
from factorasm.assembly.vocabulary import feasible_connections
from factorasm.errors import FactorConfigError
from factorasm.factors import make_factor
from factorasm.factors.imu import ImuSignalError, ImuSignals
from factorasm.factors.imu.classifier import (
    Calibration,
    ConnectionClassifier,
    ImuCheckpointError,
    fit_calibration,
    load_classifier,
    save_classifier,
)
from factorasm.factors.imu.connections import block_pairs, connection_metrics
from factorasm.factors.imu.factor import ConnectionObservations
from factorasm.factors.imu.features import FeatureSpec, LabelledPairs, pair_features, windowed_alignment
from factorasm.factors.imu.tcn import ConnectionTcn, TcnConfig, receptive_field
from factorasm.factors.imu.training import TrainSettings, train_classifier
from factorasm.geometry.lie import so3_exp

SMALL = TcnConfig(channels=(4, 4, 6), kernel_size=5, dropout=0.0, inputs=2)


def _influence(network: ConnectionTcn, length: int, at: int) -> np.ndarray:
    """Which output samples change when input sample ``at`` changes (weights and inputs made
    positive, so that no ReLU hides a dependence)."""
    network.eval()
    x = torch.ones(1, network.config.inputs, length)
    with torch.no_grad():
        for parameter in network.parameters():
            parameter.abs_()
        base = network(x)
        x[0, :, at] = 5.0
        return (network(x) - base).abs().sum(dim=1)[0].numpy() > 0


@pytest.mark.parametrize("causal", [False, True])
def test_the_receptive_field_is_as_stated_and_every_sample_gets_logits(causal: bool) -> None:
    config = TcnConfig(channels=SMALL.channels, kernel_size=5, dropout=0.0, causal=causal)
    assert receptive_field(config) == 1 + 2 * 4 * 7 == 57
    assert receptive_field(TcnConfig()) == 3025  # the paper's network
    torch.manual_seed(0)
    network = ConnectionTcn(config)
    assert network(torch.randn(3, 2, 200)).shape == (3, 2, 200)
    reached = np.flatnonzero(_influence(network, 300, 150))
    if causal:  # sample g sees samples <= g only, back to g - 56
        assert reached.min() == 150 and reached.max() == 150 + 56
    else:
        assert reached.min() == 150 - 28 and reached.max() == 150 + 28


def test_bad_network_settings_name_the_setting() -> None:
    with pytest.raises(FactorConfigError, match="kernel_size must be an odd integer"):
        TcnConfig(kernel_size=4)
    with pytest.raises(FactorConfigError, match="tcn has no setting 'layers'; settings: causal, channels"):
        TcnConfig.from_mapping({"layers": 3})
    with pytest.raises(FactorConfigError, match=r"takes \(batch, 2, samples\)"):
        ConnectionTcn(SMALL)(torch.zeros(1, 3, 10))


def _classifier(seed: int = 0, config: TcnConfig = SMALL, parts=("a", "b", "c")) -> ConnectionClassifier:
    torch.manual_seed(seed)
    return ConnectionClassifier(ConnectionTcn(config), FeatureSpec(), tuple(parts), Calibration(1.5, -0.25),
                                {"seed": seed})


def _features(pairs=(("a", "b"), ("a", "c"), ("b", "c")), length: int = 120, seed: int = 0):
    from factorasm.factors.imu.features import PairFeatures

    rng = np.random.default_rng(seed)
    return PairFeatures(tuple(pairs), np.arange(length) / 10.0, rng.random((len(pairs), 2, length)).astype(np.float32),
                        np.ones((len(pairs), length), dtype=bool))


def test_a_saved_classifier_reloads_to_identical_outputs(tmp_path) -> None:
    classifier = _classifier()
    path = save_classifier(classifier, tmp_path / "c.pt")
    again = load_classifier(path, parts=("a", "b", "c"))
    features = _features()
    np.testing.assert_array_equal(again.log_odds(features), classifier.log_odds(features))
    assert again.calibration == Calibration(1.5, -0.25) and again.parts == ("a", "b", "c")
    assert again.training == {"seed": 0}
    assert not np.array_equal(_classifier(seed=1).log_odds(features), classifier.log_odds(features))  # control


def test_bad_checkpoints_raise_typed_errors_naming_the_file_and_the_difference(tmp_path) -> None:
    path = save_classifier(_classifier(), tmp_path / "c.pt")
    with pytest.raises(ImuCheckpointError, match=r"c\.pt: trained on the blocks a, b, c, not a, b, d \(blocks it lacks: d\)"):
        load_classifier(path, parts=("a", "b", "d"))
    with pytest.raises(ImuCheckpointError, match="the same blocks in another order"):
        load_classifier(path, parts=("b", "a", "c"))
    payload = torch.load(path, weights_only=True)
    payload["tcn"]["channels"] = [4, 4, 8]  # another architecture than the weights
    torch.save(payload, tmp_path / "other.pt")
    with pytest.raises(ImuCheckpointError, match=r"other\.pt: the weights are not those of the architecture"):
        load_classifier(tmp_path / "other.pt")
    payload = torch.load(path, weights_only=True)
    payload["calibration"] = {"scale": 1.0}
    torch.save(payload, tmp_path / "uncalibrated.pt")
    with pytest.raises(ImuCheckpointError, match=r"uncalibrated\.pt: the calibration must be"):
        load_classifier(tmp_path / "uncalibrated.pt")
    (tmp_path / "text.pt").write_text("not a checkpoint")
    with pytest.raises(ImuCheckpointError, match=r"text\.pt: not a connection-classifier file"):
        load_classifier(tmp_path / "text.pt")
    torch.save({"format": "something.else"}, tmp_path / "foreign.pt")
    with pytest.raises(ImuCheckpointError, match="format 'something.else', expected 'factorasm.imu_connection'"):
        load_classifier(tmp_path / "foreign.pt")
    with pytest.raises(ImuCheckpointError, match="no such connection-classifier file"):
        load_classifier(tmp_path / "missing.pt")


def _rigid_signals(length: int, seed: int) -> tuple[ImuSignals, np.ndarray]:
    """Three blocks at 50 Hz: a and b on one body (b's frame turned by a fixed rotation), c
    turning on its own at the same speed about another axis. Returns the signals and R_a_b."""
    rng = np.random.default_rng(seed)
    t = np.arange(length) / 50.0
    w_a = np.stack([np.sin(t), np.cos(1.3 * t), 0.5 * np.sin(0.7 * t)], axis=1) * 2.0
    r_ab = so3_exp(rng.normal(size=3))
    w_b = w_a @ r_ab  # w_b = R_b_a w_a = R_a_b^T w_a (row vectors)
    speed = np.linalg.norm(w_a, axis=1, keepdims=True)
    w_c = speed * np.stack([np.cos(3 * t), np.sin(3 * t), 0 * t], axis=1)  # same speed, another axis
    gravity = np.array([0.0, 0.0, 9.80665])
    accel = np.stack([np.tile(gravity, (length, 1)), np.tile(gravity @ r_ab, (length, 1)), np.tile(gravity, (length, 1))])
    return ImuSignals(("a", "b", "c"), t, np.stack([w_a, w_b, w_c]), accel, np.ones((3, length), dtype=bool)), r_ab


def test_relative_inputs_vanish_on_a_rigid_link_and_not_between_blocks_turning_at_one_speed() -> None:
    signals, r_ab = _rigid_signals(1000, seed=3)
    pairs = [("a", "b"), ("a", "c")]
    relative = pair_features(signals, pairs, FeatureSpec("relative", rate_hz=10.0, window_s=2.0))
    magnitudes = pair_features(signals, pairs, FeatureSpec("magnitudes", rate_hz=10.0))
    assert relative.inputs.shape == (2, 4, 200) and magnitudes.inputs.shape == (2, 2, 200)
    np.testing.assert_allclose(relative.times, signals.times[:1000].reshape(200, 5).mean(axis=1))
    # the speeds are block means of |w| and agree for both pairs: magnitudes cannot tell them apart
    np.testing.assert_allclose(magnitudes.inputs[0, 0], np.linalg.norm(signals.gyro[0], axis=1).reshape(200, 5).mean(1),
                               rtol=1e-6)
    np.testing.assert_allclose(magnitudes.inputs[1, 0], magnitudes.inputs[1, 1], rtol=1e-5)
    assert relative.inputs[0, 2].max() < 1e-4 and relative.inputs[0, 3].max() < 1e-4  # rigid: residuals vanish
    assert np.median(relative.inputs[1, 2]) > 0.5  # the same speed about another axis: the gyro residual stays
    rotation = windowed_alignment(signals.gyro[0], signals.gyro[1], np.ones(1000, dtype=bool), 50)
    np.testing.assert_allclose(rotation[500], r_ab, atol=1e-8)


def test_feature_rates_must_divide_the_imu_rate() -> None:
    signals, _ = _rigid_signals(100, seed=0)
    with pytest.raises(ImuSignalError, match="must divide the IMU rate 50.0 Hz"):
        pair_features(signals, [("a", "b")], FeatureSpec(rate_hz=15.0))
    with pytest.raises(ImuSignalError, match="IMU inputs must be one of 'magnitudes', 'relative'"):
        FeatureSpec(inputs="quaternions")


def test_a_padded_sequence_in_a_batch_gets_its_outputs_alone() -> None:
    torch.manual_seed(3)
    network = ConnectionTcn(SMALL).eval()
    short, long = torch.randn(1, 2, 60), torch.randn(1, 2, 100)
    batch = torch.cat([torch.nn.functional.pad(short, (0, 40)), long])
    inside = torch.zeros(2, 100, dtype=torch.bool)
    inside[0, :60], inside[1] = True, True
    with torch.no_grad():
        alone, together = network(short)[0], network(batch, inside)
        unmasked, long_alone = network(batch), network(long)[0]
    np.testing.assert_allclose(together[0, :, :60].numpy(), alone.numpy(), atol=1e-6)
    np.testing.assert_allclose(together[1].numpy(), long_alone.numpy(), atol=1e-6)
    # the control: without the mask the padding's activations reach the short sequence's end
    assert (unmasked[0, :, :60] - alone).abs().max() > 1e-3
    with pytest.raises(FactorConfigError, match=r"inside must be \(batch, samples\)"):
        network(batch, inside[:, :50])


def test_length_batches_cover_every_pair_once_and_cut_padding() -> None:
    from factorasm.factors.imu.training import length_batches

    lengths = np.random.default_rng(0).integers(500, 4500, size=350)

    def padding(batches: list[np.ndarray]) -> float:
        return 1 - lengths.sum() / sum(len(b) * lengths[b].max() for b in batches)

    pooled = length_batches(np.random.default_rng(1), lengths, 16, 8)
    assert sorted(np.concatenate(pooled).tolist()) == list(range(350))
    assert all(len(b) == 16 for b in pooled[:-1] if len(b) != 350 % 16) and max(map(len, pooled)) == 16
    random = length_batches(np.random.default_rng(1), lengths, 16, 1)  # pools of one batch: random batching
    assert sorted(np.concatenate(random).tolist()) == list(range(350))
    assert padding(pooled) < 0.2 < 0.3 < padding(random)


def test_calibration_of_separated_classes_stays_finite_at_platts_targets() -> None:
    z = np.r_[np.full(30, 2.0), np.full(10, -2.0)]
    truth = np.r_[np.ones(30, dtype=bool), np.zeros(10, dtype=bool)]
    fitted = fit_calibration(z, truth)
    assert np.isfinite([fitted.scale, fitted.shift]).all()
    probability = 1 / (1 + np.exp(-fitted(np.array([2.0, -2.0]))))
    np.testing.assert_allclose(probability, [31 / 32, 1 / 12], rtol=1e-4)


def test_calibration_recovers_a_known_platt_scaling() -> None:
    rng = np.random.default_rng(5)
    z = rng.normal(scale=3.0, size=40_000)
    truth = rng.random(z.size) < 1 / (1 + np.exp(-(0.5 * z - 1.0)))
    fitted = fit_calibration(z, truth)
    assert abs(fitted.scale - 0.5) < 0.03 and abs(fitted.shift + 1.0) < 0.05
    assert fit_calibration(z, np.ones(z.size, dtype=bool)) == Calibration()


def _video(name: str, seed: int, length: int = 300) -> LabelledPairs:
    """Clean pair inputs: connected pairs turn at one speed, apart pairs independently; the
    connection switches on halfway for some pairs."""
    from factorasm.factors.imu.features import PairFeatures

    rng = np.random.default_rng(seed)
    truth = np.zeros((6, length), dtype=bool)
    truth[:3, length // 2:] = True
    truth[3, :] = True
    first = np.abs(rng.normal(size=(6, length))).astype(np.float32)
    second = np.where(truth, first, np.abs(rng.normal(size=(6, length)))).astype(np.float32)
    pairs = tuple((f"p{k}", f"q{k}") for k in range(6))
    return LabelledPairs(name, PairFeatures(pairs, np.arange(length) / 10.0, np.stack([first, second], axis=1),
                                            np.ones((6, length), dtype=bool)), truth)


def test_training_learns_clean_signals_and_is_repeatable_by_seed() -> None:
    train = [_video(f"t{k}", k) for k in range(6)]
    validation = [_video("v0", 100), _video("v1", 101)]
    test = _video("x", 200)
    config = TcnConfig(channels=(8, 8), kernel_size=5, dropout=0.0)
    settings = TrainSettings(epochs=12, learning_rate=1e-2, batch_pairs=8, pairs_per_epoch=None)
    classifier = train_classifier(train, validation, ("p", "q"), FeatureSpec(), config, settings, seed=7, progress=False)
    metrics = connection_metrics(classifier.log_odds(test.features) > 0, test.truth)
    assert metrics["f1"] > 90 and metrics["accuracy"] > 90, metrics
    assert classifier.training["train_videos"] == [v.name for v in train]
    assert classifier.training["validation_videos"] == ["v0", "v1"]
    assert 1 <= classifier.training["chosen_epoch"] <= 12
    again = train_classifier(train, validation, ("p", "q"), FeatureSpec(), config, settings, seed=7, progress=False)
    np.testing.assert_array_equal(again.logits(test.features), classifier.logits(test.features))


MODEL = load_model("duplo_blocks")


def test_pairs_in_one_component_score_positive_and_split_pairs_negative() -> None:
    parts = ["red_2x2", "blue_2x4", "green_2x2"]
    pairs = block_pairs(parts)  # (red, blue), (red, green), (blue, green)
    joined, empty = _two_states()
    connected = np.array([[8.0, -8.0, -8.0]])  # the classifier: red and blue on one body, green apart
    observations = ConnectionObservations.create(pairs, np.repeat(connected, 4, axis=0))
    for form in ("inner_product", "log_likelihood"):
        factor = make_factor("imu_connection", {"form": form, "weight": 2.0})
        scores = factor.score(observations, [joined, empty])
        assert scores.shape == (4, 2) and (scores[:, 0] > scores[:, 1]).all()
    inner = make_factor("imu_connection").score(observations, [joined, empty])[0]
    np.testing.assert_allclose(inner, [3 * np.tanh(4.0), np.tanh(4.0)])  # all three agree / two of three agree
    loglik = make_factor("imu_connection", {"form": "log_likelihood"}).score(observations, [joined])[0, 0]
    np.testing.assert_allclose(loglik, 3 * -np.log1p(np.exp(-8.0)))
    invalid = ConnectionObservations.create(pairs, np.repeat(connected, 4, axis=0), np.zeros((4, 3), dtype=bool))
    np.testing.assert_array_equal(make_factor("imu_connection").score(invalid, [joined, empty]), 0.0)


def _two_states() -> list[AssemblyState]:
    """The blocks model with red_2x2 on blue_2x4 (any valid seat), and the empty state."""
    empty = AssemblyState.empty(MODEL)
    joined = next(s for _, s in feasible_connections(empty) if set(s.component_of("red_2x2")) == {"red_2x2", "blue_2x4"})
    return [joined, empty]


def test_scores_are_computed_per_partition_and_equal_the_per_state_sum() -> None:
    states = _two_states()
    pairs = block_pairs(MODEL.part_names)
    rng = np.random.default_rng(0)
    observations = ConnectionObservations.create(pairs, rng.normal(scale=3, size=(5, len(pairs))))
    factor = make_factor("imu_connection", {"form": "log_likelihood"})
    scores = factor.score(observations, states * 3)
    for s, state in enumerate(states * 3):
        together = np.array([b in state.component_of(a) for a, b in pairs])
        z = observations.log_odds
        expected = np.where(together, -np.log1p(np.exp(-z)), -np.log1p(np.exp(z))).sum(axis=1)
        np.testing.assert_allclose(scores[:, s], expected)
    terms = factor.linear_terms(observations, states)
    np.testing.assert_allclose(terms.terms["weight"][:, :, 0], factor.score(observations, states))


def test_bad_connection_observations_raise_typed_errors() -> None:
    states = _two_states()
    with pytest.raises(FactorConfigError, match="block 'purple_2x2', which model 'duplo_blocks' lacks"):
        make_factor("imu_connection").score(ConnectionObservations.create([("red_2x2", "purple_2x2")], np.zeros((2, 1))),
                                            states)
    with pytest.raises(FactorConfigError, match=r"pair \('a', 'b'\) at sample 1 is nan but marked valid"):
        ConnectionObservations.create([("a", "b")], np.array([[0.0], [np.nan]]), np.ones((2, 1), dtype=bool))
    with pytest.raises(FactorConfigError, match=r"pair \('a', 'b'\) at sample 0 is inf but marked valid"):
        ConnectionObservations.create([("a", "b")], np.array([[np.inf], [0.0]]), np.ones((2, 1), dtype=bool))
    with pytest.raises(ImuSignalError, match="training has no setting 'epoch'; settings: batch_pairs, epochs"):
        TrainSettings.from_mapping({"epoch": 15})
    with pytest.raises(FactorConfigError, match="tcn channels must be a list of integers"):
        TcnConfig.from_mapping({"channels": 8})
    with pytest.raises(FactorConfigError, match="form must be one of 'inner_product', 'log_likelihood'"):
        make_factor("imu_connection", {"form": "cosine"})
    with pytest.raises(FactorConfigError, match="classifier has no setting 'layers'"):
        make_factor("imu_connection", {"classifier": {"layers": 3}})


def test_observations_move_to_a_frame_grid_by_the_nearest_sample() -> None:
    from factorasm.factors.imu.factor import on_frames

    samples = np.arange(10) * 0.1  # 10 Hz
    observations = ConnectionObservations.create([("a", "b")], np.arange(10.0)[:, None])
    frames = np.array([-0.5, 0.0, 0.04, 0.06, 0.333, 0.95, 1.2])  # 30 Hz-ish frames, two outside
    moved = on_frames(observations, samples, frames)
    np.testing.assert_array_equal(moved.valid[:, 0], [False, True, True, True, True, True, False])
    np.testing.assert_array_equal(moved.log_odds[moved.valid[:, 0], 0], [0.0, 0.0, 1.0, 3.0, 9.0])
    with pytest.raises(FactorConfigError, match="sample times must be"):
        on_frames(observations, samples[::-1], frames)


def test_a_device_torch_cannot_use_is_a_typed_error_naming_the_devices_here() -> None:
    from factorasm.factors.imu.training import check_device

    assert check_device("cpu") == torch.device("cpu")
    with pytest.raises(ImuSignalError, match=r"device 'gpu' is not a torch device .*devices here: cpu"):
        check_device("gpu")
    with pytest.raises(ImuSignalError, match=r"only cpu and cuda are supported"):
        check_device("meta")
    if not torch.cuda.is_available():
        with pytest.raises(ImuSignalError, match=r"device 'cuda': torch sees no CUDA device here; devices here: cpu"):
            check_device("cuda")
    else:
        with pytest.raises(ImuSignalError, match=r"CUDA devices; devices here"):
            check_device(f"cuda:{torch.cuda.device_count()}")

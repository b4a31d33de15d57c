"""The calibrated Ŝ_a: Platt and temperature fits, the saved file, and the command that writes it."""

from __future__ import annotations

import json

import numpy as np
import pytest

from etts.calibration import Calibration, sigmoid
from etts.data.pairs import PreferenceData, make_pairs
from etts.engine.scoring import MissingCalibrationError, normalize
from etts.engine.strategies import EttsConfig
from etts.engine.tts_policy import MissingComponentError, TTSPolicy
from etts.train.calibration import calibration_metrics, fit_calibration, fit_platt, fit_temperature
from etts.verifiers.scripted import FixedActionVerifier, FixedReasoningVerifier
from tests.conftest import RecordingPolicy, make_obs


def test_platt_fit_recovers_the_generating_logistic():
    rng = np.random.default_rng(0)
    s = rng.normal(size=40000)
    y = rng.random(s.size) < sigmoid(2.0 * s - 0.5)
    a, b = fit_platt(s, y)
    assert abs(a - 2.0) < 0.08 and abs(b + 0.5) < 0.05


def test_temperature_fit_recovers_the_bradley_terry_scale():
    rng = np.random.default_rng(1)
    gap = np.abs(rng.normal(size=40000))
    # the first of each pair wins with probability σ(1.5 · gap): d = S_w - S_l is ±gap
    first_wins = rng.random(gap.size) < sigmoid(1.5 * gap)
    d = np.where(first_wins, gap, -gap)
    assert abs(fit_temperature(d) - 1.5) < 0.08
    assert fit_temperature(-np.abs(d)) == 0.0  # a verifier always wrong: no usable scale


def _synthetic(n: int, k: int, seed: int, quality: float = 3.0):
    """Scores that track minus the error with noise, as a useful verifier's would."""
    rng = np.random.default_rng(seed)
    errors = rng.uniform(0.0, 0.3, (n, k))
    scores = -quality * errors + rng.normal(scale=0.2, size=(n, k))
    pairs = np.concatenate([np.c_[np.full(len(p), s), p] for s in range(n)
                            if len(p := make_pairs(errors[s], rng, 0.01, 8))])
    return scores, errors, pairs


def test_fit_calibration_is_calibrated_on_held_out_samples():
    scores, errors, pairs = _synthetic(600, 8, 2)
    fit = np.arange(600) < 420
    cal = fit_calibration(scores, errors, np.ones_like(errors, bool), pairs, fit, "platt")
    assert cal.scale > 0 and cal.method == "platt"
    m = cal.info["held_out_labels"]
    assert m["ece"] < 0.05 and 0.4 < m["positives"] < 0.6  # the median policy sample is the label threshold
    # the calibrated Ŝ_a is batch-independent and monotone in S_a
    x = np.array([-1.0, 0.0, 1.0])
    np.testing.assert_allclose(normalize("calibrated", x, cal), sigmoid(cal.scale * x + cal.bias))
    assert normalize("calibrated", x[:1], cal)[0] == normalize("calibrated", x, cal)[0]
    t = fit_calibration(scores, errors, np.ones_like(errors, bool), pairs, fit, "temperature")
    assert t.scale > 0 and abs(t(np.median(scores[fit]))[()] - 0.5) < 1e-9
    with pytest.raises(ValueError, match="method"):
        fit_calibration(scores, errors, np.ones_like(errors, bool), pairs, fit, "isotonic")


def test_a_useless_verifier_gets_a_constant_calibration():
    scores, errors, pairs = _synthetic(400, 6, 3, quality=-3.0)  # scores rise with the error
    cal = fit_calibration(scores, errors, np.ones_like(errors, bool), pairs, np.arange(400) < 300)
    assert cal.scale == 0.0 and np.ptp(cal(scores)) == 0.0


def test_calibration_metrics_of_a_perfectly_calibrated_forecast():
    rng = np.random.default_rng(4)
    p = rng.random(50000)
    m = calibration_metrics(p, rng.random(p.size) < p)
    assert m["ece"] < 0.01 and m["n"] == 50000


def test_calibration_round_trips_and_is_required_when_named(tmp_path):
    cal = Calibration(0.7, -0.1, "platt", {"command": "etts train calibrate-action-verifier ..."})
    path = cal.save(tmp_path)
    assert path.name == "calibration.json" and Calibration.load(tmp_path) == cal
    assert Calibration.find(tmp_path / "nowhere") is None
    with pytest.raises(MissingCalibrationError, match="calibrate-action-verifier"):
        normalize("calibrated", np.zeros(3))
    with pytest.raises(MissingComponentError, match="calibrate-action-verifier"):
        TTSPolicy(RecordingPolicy(), EttsConfig(normalizer="calibrated").build(), FixedReasoningVerifier([0.5]),
                  FixedActionVerifier([0.0]), None)


def test_the_engine_uses_the_action_verifiers_calibration():
    av = FixedActionVerifier([0.0, 2.0])
    av.calibration = Calibration(1.0, -1.0)  # type: ignore[attr-defined]
    cfg = EttsConfig(normalizer="calibrated", interval=1, verify_first_step=True, epsilon=0.0, threshold=0.0,
                     action_samples=2, reasoning_samples=1)
    tts = TTSPolicy(RecordingPolicy(), cfg.build(), FixedReasoningVerifier([0.5]), av, None)
    tts.reset(0)
    d = tts.step(make_obs()).decision
    np.testing.assert_allclose([c.s_a_hat for c in d.candidates], sigmoid(np.array([-1.0, 1.0])))


@pytest.mark.slow
def test_the_command_writes_a_recreatable_calibration_next_to_a_copy_of_the_weights(tmp_path, torch_one_thread):
    import shutil

    from etts.train.calibration import main
    from etts.verifiers.reward_model import RewardModelConfig
    from etts.weights import resolve

    model = tmp_path / "av"
    shutil.copytree(resolve("etts:weights/action_verifier"), model)
    rng = np.random.default_rng(5)
    n, k = 12, 5
    errors = rng.uniform(0, 0.3, (n, k))
    data = PreferenceData(
        images=rng.integers(0, 256, (n, 32, 32, 3), dtype=np.uint8), instructions=np.array(["pick up the bowl"] * n),
        experts=np.zeros((n, 7)), candidates=rng.uniform(-1, 1, (n, k, 7)), errors=errors,
        pairs=np.concatenate([np.c_[np.full(len(p), s), p] for s in range(n) if len(p := make_pairs(errors[s], rng))]),
        low=-np.ones(7), high=np.ones(7), episodes=np.arange(n) // 2, sources=np.zeros((n, k), np.int64),
    )
    path = data.save(tmp_path / "held_out.npz")
    assert main(["--model", str(model), "--data", str(path), "--seed", "3"]) == 0
    saved = json.loads((model / "calibration.json").read_text())
    assert saved["method"] == "temperature" and "--data held_out.npz" in saved["info"]["command"]
    assert main(["--model", str(model), "--data", str(path), "--seed", "3", "--out", str(tmp_path / "again.json")]) == 0
    again = json.loads((tmp_path / "again.json").read_text())
    assert (again["scale"], again["bias"]) == (saved["scale"], saved["bias"])  # the same command, the same fit
    av = RewardModelConfig(path=str(model), device="cpu").build()
    assert av.calibration is not None and av.calibration.scale == saved["scale"]

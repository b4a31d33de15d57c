import numpy as np
import pytest

from etts.config import parse_component
from etts.protocols import ActionVerifier
from etts.types import Observation, Reasoning
from etts.verifiers.base import ActionVerifierConfig
from etts.verifiers.reward_model import ActionBins, RewardModelConfig
from etts.verifiers.reward_net import RewardNet
from tests.backends.helpers import image, tiny

LOW, HIGH = (-1.0, -1.0, 0.0), (1.0, 1.0, 2.0)


def test_bins_cover_bounds_and_clip():
    bins = ActionBins(LOW, HIGH)
    a = np.array([[-1.0, 1.0, 0.0], [0.0, 0.0, 1.0], [5.0, -5.0, 2.0]])
    b = bins.to_bins(a)
    np.testing.assert_array_equal(b[0], [0, 255, 0])
    np.testing.assert_array_equal(b[1], [128, 128, 128])
    np.testing.assert_array_equal(b[2], [255, 0, 255])  # out of bounds clips
    x = np.random.default_rng(0).uniform(LOW, HIGH, size=(50, 3))
    assert np.all(np.abs(bins.centers(bins.to_bins(x)) - x) <= (np.array(HIGH) - LOW) / 256 / 2 + 1e-12)
    assert np.all(np.diff(bins.to_bins(np.linspace(-1, 1, 20)[:, None].repeat(3, 1))[:, 0]) >= 0)
    ids = bins.token_ids(np.zeros((4, 2, 3)), offset=1000)  # chunks flatten to H*D tokens
    assert ids.shape == (4, 6) and ids.min() >= 1000 and ids.max() < 1256


def test_bins_validate():
    with pytest.raises(ValueError, match="same non-zero length"):
        ActionBins((0.0,), (1.0, 2.0))
    with pytest.raises(ValueError, match="exceed"):
        ActionBins((0.0, 1.0), (1.0, 1.0))
    with pytest.raises(ValueError, match="dimensions"):
        ActionBins(LOW, HIGH).to_bins(np.zeros((2, 4)))


@pytest.fixture(scope="module")
def net():
    model, proc = tiny()
    return RewardNet(model, proc, ActionBins(LOW, HIGH))


def test_action_tokens_are_the_spare_embedding_rows(net):
    assert net.offset == len(net.processor.tokenizer)  # the 256 rows past the tokenizer
    encs = net.encode(image(0), "open the drawer", np.array([[0.0, 0.0, 1.0], [1.0, -1.0, 0.0]]))
    assert encs[0].ids[:-3] == encs[1].ids[:-3]
    assert encs[1].ids[-3:] == [net.offset + 255, net.offset + 0, net.offset + 0]


def test_scores_batched_prefix_equal_plain(net):
    actions = np.random.default_rng(1).uniform(LOW, HIGH, size=(6, 3))
    encs = net.encode(image(0), "open the drawer", actions)
    s = net.score(image(0), "open the drawer", actions)
    assert s.shape == (6,) and np.all(np.isfinite(s)) and np.ptp(s) > 0
    plain = net.rewards(encs, grad=True).detach().double().numpy()
    np.testing.assert_allclose(s, plain, atol=1e-5, rtol=0)
    one = [net.score(image(0), "open the drawer", a[None])[0] for a in actions]
    np.testing.assert_allclose(s, one, atol=1e-5, rtol=0)
    assert net.score(image(0), "x", np.zeros((0, 3))).shape == (0,)


def test_frozen_vision_cache_equals_full_forward(net):
    actions = np.random.default_rng(3).uniform(LOW, HIGH, size=(4, 3))
    encs = net.encode(image(4), "open the drawer", actions)
    full = net.rewards(encs, grad=True).detach()
    visual = net.backbone.model.visual
    visual.requires_grad_(False)
    try:
        cached = net.rewards(encs, grad=True)
        again = net.rewards(encs, grad=True)
        assert len(net._vision_cache) == 1  # one distinct image, encoded once
        assert cached.requires_grad
    finally:
        visual.requires_grad_(True)
        net._vision_cache.clear()
    np.testing.assert_allclose(cached.detach().numpy(), full.numpy(), atol=1e-5)
    np.testing.assert_allclose(again.detach().numpy(), full.numpy(), atol=1e-5)


def test_checkpoint_round_trip_and_registered_verifier(net, tmp_path):
    path = net.save(tmp_path / "rm")
    cfg = parse_component(ActionVerifierConfig, {"type": "reward_model", "path": str(path)}, "action_verifier")
    assert isinstance(cfg, RewardModelConfig)
    v = cfg.build()
    assert isinstance(v, ActionVerifier)
    obs = Observation(images={"agentview": image(2)}, state=np.zeros(3), instruction="open the drawer")
    actions = np.random.default_rng(2).uniform(LOW, HIGH, size=(5, 3))
    got = v.score(obs, "open the drawer", Reasoning("TASK: open"), actions)
    np.testing.assert_allclose(got, net.score(image(2), "open the drawer", actions), atol=1e-6)
    with pytest.raises(FileNotFoundError, match="etts train action-verifier"):
        RewardModelConfig(path=str(tmp_path / "nothing")).build()


def test_reasoning_is_shown_only_when_asked(net, tmp_path):
    a = np.zeros((2, 3))
    with_r = net.score(image(0), "open the drawer", a, reasoning="TASK: open the drawer")
    without = net.score(image(0), "open the drawer", a)
    assert not np.allclose(with_r, without)


def test_llava_backbone_scores_trains_and_round_trips(tmp_path):
    from tests.policies.tiny import char_tokenizer, scene_image, tiny_llava

    model, proc = tiny_llava(char_tokenizer(), hidden=32)
    proc.tokenizer.padding_side = "left"
    llava = RewardNet(model, proc, ActionBins(LOW, HIGH))
    assert not llava.backend.qwen and llava.offset == len(proc.tokenizer) - 1 - 256  # below <image>
    actions = np.random.default_rng(5).uniform(LOW, HIGH, size=(4, 3))
    s = llava.score(scene_image(0), "open the drawer", actions)
    one = [llava.score(scene_image(0), "open the drawer", a[None])[0] for a in actions]
    np.testing.assert_allclose(s, one, atol=1e-5, rtol=0)
    r = llava.rewards(llava.encode(scene_image(0), "open the drawer", actions), grad=True)
    r.sum().backward()
    assert llava.head.weight.grad is not None
    back = RewardNet.load(llava.save(tmp_path / "llava_rm"))
    np.testing.assert_allclose(back.score(scene_image(0), "open the drawer", actions), s, atol=1e-5)

import numpy as np
import pytest

from etts.backends.base import ImageTypeError, Message, VLMBackend, user
from etts.backends.config import VLM_BACKENDS, TransformersBackendConfig, VLMBackendConfig, release_shared
from etts.backends.hf_forward import shared_prefix_length
from etts.config import ConfigError, parse_component
from tests.backends.helpers import backend, image, verifier_convs


def test_p_yes_is_a_probability():
    be = backend()
    answers = be.score_yes_no(verifier_convs(4))
    p = np.array([a.p_yes for a in answers])
    assert p.shape == (5,) and np.all((p > 0) & (p < 1))
    assert all(a.ok and a.yes_mass > 0 and a.no_mass > 0 for a in answers)
    np.testing.assert_allclose(p, [a.yes_mass / (a.yes_mass + a.no_mass) for a in answers])


def test_batched_equals_one_by_one_and_prefix_equals_batched():
    be = backend()
    convs = verifier_convs(6)  # different suffix lengths, one suffix carries its own image
    one = np.array([be.score_yes_no([c], use_prefix=False)[0].p_yes for c in convs])
    plain = np.array([a.p_yes for a in be.score_yes_no(convs, use_prefix=False)])
    before = be.stats["prefix_batches"]
    cached = np.array([a.p_yes for a in be.score_yes_no(convs, use_prefix=True)])
    assert be.stats["prefix_batches"] == before + 1  # the prefix path really ran
    np.testing.assert_allclose(plain, one, atol=1e-5, rtol=0)
    np.testing.assert_allclose(cached, plain, atol=1e-5, rtol=0)
    logits_plain = be.next_token_logits(convs, use_prefix=False)
    logits_cached = be.next_token_logits(convs, use_prefix=True)
    assert float((logits_plain - logits_cached).abs().max()) < 1e-4


def test_prefix_chunks_match_one_chunk():
    be = backend()
    convs = verifier_convs(6)
    full = be.next_token_logits(convs, use_prefix=True)
    be.max_batch = 2
    try:
        chunked = be.next_token_logits(convs, use_prefix=True)
    finally:
        be.max_batch = 32
    assert float((full - chunked).abs().max()) < 1e-5


def test_prefix_stops_before_differing_images():
    be = backend()
    a = [user("same text before the picture, long enough to share. ", image(1), " tail a")]
    b = [user("same text before the picture, long enough to share. ", image(2), " tail a")]
    encs = be.encode([a, b])
    p = shared_prefix_length(encs)
    start = encs[0].spans[0][0]
    assert p <= start - 1  # the differing image is not in the shared prefix
    plain = np.array([r.p_yes for r in be.score_yes_no([a, b], use_prefix=False)])
    cached = np.array([r.p_yes for r in be.score_yes_no([a, b], use_prefix=True)])
    np.testing.assert_allclose(cached, plain, atol=1e-5, rtol=0)
    assert plain[0] != plain[1]  # the image matters


def test_text_only_and_multi_turn_conversations():
    be = backend()
    convs = [
        [user("Is the sky blue? Answer yes or no.")],
        [Message("system", ("You judge robots.",)), user("Is this fine?"), Message("assistant", ("Maybe.",)), user("Sure?")],
    ]
    p = be.p_yes(convs)
    assert p.shape == (2,) and np.all((p > 0) & (p < 1))


def test_generation_returns_text_and_is_seeded():
    be = backend()
    convs = verifier_convs(2, with_suffix_image=False)
    greedy = be.generate(convs, max_new_tokens=6)
    assert len(greedy) == 2 and all(isinstance(t, str) for t in greedy)
    assert greedy == be.generate(convs, max_new_tokens=6)
    s1 = be.generate(convs, max_new_tokens=6, temperature=1.0, seed=5)
    s2 = be.generate(convs, max_new_tokens=6, temperature=1.0, seed=5)
    assert s1 == s2 and all(len(t) > 0 for t in s1)
    assert be.generate([], max_new_tokens=3) == [] and be.score_yes_no([]) == []


def test_wrong_image_type_is_rejected_before_the_model():
    be = backend()
    with pytest.raises(ImageTypeError, match="uint8"):
        be.score_yes_no([[user("look", image(0).astype(np.float32))]])
    with pytest.raises(ImageTypeError):
        be.generate([[user("look", b"\x89PNG")]])  # type: ignore[arg-type]


def test_backend_configs_parse_and_share():
    cfg = parse_component(VLMBackendConfig, {"type": "transformers", "model": "tiny:32"}, "verifier.backend")
    assert isinstance(cfg, TransformersBackendConfig)
    assert set(VLM_BACKENDS.names()) >= {"transformers", "vllm", "openai"}
    with pytest.raises(ConfigError, match="one of|did you mean"):
        parse_component(VLMBackendConfig, {"type": "transformer"}, "verifier.backend")
    with pytest.raises(ConfigError, match="verifier.backend.max_batch"):
        parse_component(VLMBackendConfig, {"type": "transformers", "max_batch": 0}, "verifier.backend")
    try:
        a, b = cfg.build(), cfg.build()
        assert a is b and isinstance(a, VLMBackend)
    finally:
        release_shared()


def test_other_vlm_families_use_the_plain_path():
    from etts.backends.transformers import TransformersBackend
    from tests.policies.tiny import char_tokenizer, scene_image, tiny_llava

    tok = char_tokenizer(extra_tokens=["yes", "Yes", "no", "No"])
    model, proc = tiny_llava(tok, hidden=32)
    tok.padding_side = "left"
    be = TransformersBackend(model, proc)
    assert not be.qwen  # LLaVA: no M-RoPE encoder, plain batches only
    convs = [[user("Is it done? ", scene_image(0), f"Trace {'x' * k}")] for k in range(3)]
    one = np.array([be.p_yes([c])[0] for c in convs])
    batch = be.p_yes(convs)
    assert np.all((batch > 0) & (batch < 1))
    np.testing.assert_allclose(batch, one, atol=1e-5, rtol=0)
    assert all(isinstance(t, str) for t in be.generate(convs[:2], max_new_tokens=4))


@pytest.mark.gpu
def test_cuda_matches_cpu():  # pragma: no cover - GPU only
    import copy

    import torch

    from etts.backends.transformers import TransformersBackend
    from tests.backends.helpers import tiny

    if not torch.cuda.is_available():
        pytest.skip("no CUDA device")
    model, proc = tiny()
    gpu = TransformersBackend(copy.deepcopy(model).cuda(), proc)
    convs = verifier_convs(4)
    np.testing.assert_allclose(gpu.p_yes(convs), backend().p_yes(convs), atol=1e-4)
    cached = np.array([a.p_yes for a in gpu.score_yes_no(convs, use_prefix=True)])
    plain = np.array([a.p_yes for a in gpu.score_yes_no(convs, use_prefix=False)])
    np.testing.assert_allclose(cached, plain, atol=1e-5)

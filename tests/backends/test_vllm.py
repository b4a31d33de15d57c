import importlib.util
from types import SimpleNamespace

import numpy as np
import pytest

from etts.backends.base import BackendError, BackendUnavailable, yes_no_from_top_logprobs
from etts.backends.config import VLLMBackendConfig
from etts.backends.vllm import top_from_vllm_logprobs

HAS_VLLM = importlib.util.find_spec("vllm") is not None


@pytest.mark.skipif(HAS_VLLM, reason="checks the message shown when vLLM is not installed")
def test_missing_vllm_names_the_extra():
    with pytest.raises(BackendUnavailable, match=r"pip install 'etts\[vllm\]'"):
        VLLMBackendConfig(model="x", share=False).build()


def test_vllm_logprob_step_to_p_yes():
    step = {
        11: SimpleNamespace(logprob=float(np.log(0.5)), decoded_token="Yes"),
        12: SimpleNamespace(logprob=float(np.log(0.25)), decoded_token="no"),
        13: SimpleNamespace(logprob=float(np.log(0.25)), decoded_token="The"),
    }
    r = yes_no_from_top_logprobs(top_from_vllm_logprobs(step))
    assert r.ok and r.p_yes == pytest.approx(2 / 3)
    with pytest.raises(BackendError, match="no logprobs"):
        top_from_vllm_logprobs(None)


@pytest.mark.gpu
@pytest.mark.skipif(not HAS_VLLM, reason="vLLM is a GPU-only extra")
def test_vllm_matches_transformers_on_a_tiny_folder(tmp_path):  # pragma: no cover - GPU only
    from etts.backends.transformers import TransformersBackend
    from etts.models.tiny import build_tiny_vlm, save_tiny
    from tests.backends.helpers import teach_yes_no, verifier_convs

    model, proc = build_tiny_vlm(hidden=64, seed=0)
    teach_yes_no(model, proc)
    folder = save_tiny(model, proc, tmp_path / "tiny")
    be = VLLMBackendConfig(model=str(folder), share=False, gpu_memory_utilization=0.3, max_model_len=2048).build()
    convs = verifier_convs(3)
    got = be.p_yes(convs)
    want = TransformersBackend(model, proc).p_yes(convs)
    np.testing.assert_allclose(got, want, atol=2e-2)
    assert all(isinstance(t, str) for t in be.generate(convs, max_new_tokens=4))

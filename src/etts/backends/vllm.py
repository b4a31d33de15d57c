"""The `vllm` engine: vLLM's offline `LLM` with automatic prefix caching (GPU).

The verifier's batches share system prompt, observation and history, so vLLM's prefix cache
serves the shared KV blocks to every candidate (the paper's efficiency optimisation). P(yes)
comes from the top log-probabilities of one generated token. vLLM is an optional, GPU-only
extra: `pip install 'etts[vllm]'`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from etts.backends.base import (
    BackendError,
    BackendUnavailable,
    Conversation,
    VLMBackend,
    YesNo,
    to_openai_messages,
    yes_no_from_top_logprobs,
)


def import_vllm() -> Any:
    """Imports vllm or raises BackendUnavailable naming the extra."""
    try:
        import vllm
    except ImportError as e:
        raise BackendUnavailable(
            f"the vllm engine needs vLLM (GPU only): pip install 'etts[vllm]' ({e})"
        ) from None
    return vllm


def top_from_vllm_logprobs(step: Any) -> list[tuple[str, float]]:
    """(token text, logprob) pairs from one step of vLLM's `CompletionOutput.logprobs`."""
    if not step:
        raise BackendError("vLLM returned no logprobs for the answer token")
    return [(str(getattr(lp, "decoded_token", "") or ""), float(lp.logprob)) for lp in step.values()]


class VLLMBackend(VLMBackend):
    """vLLM offline engine.

    Args:
        config: a `VLLMBackendConfig`.
    """

    name = "vllm"

    def __init__(self, config: Any) -> None:
        vllm = import_vllm()
        self._vllm = vllm
        self.config = config
        kwargs: dict[str, Any] = {
            "model": config.model,
            "dtype": config.dtype,
            "gpu_memory_utilization": config.gpu_memory_utilization,
            "tensor_parallel_size": config.tensor_parallel_size,
            "enable_prefix_caching": config.enable_prefix_caching,
            "limit_mm_per_prompt": {"image": config.max_images},
        }
        if config.max_model_len:
            kwargs["max_model_len"] = config.max_model_len
        self.llm = vllm.LLM(**kwargs)

    def _chat(self, convs: Sequence[Conversation], params: Any) -> list[Any]:
        messages = [to_openai_messages(c) for c in convs]
        try:
            return list(self.llm.chat(messages, sampling_params=params, use_tqdm=False))
        except Exception as e:  # surface engine failures with the engine's name
            raise BackendError(f"vLLM chat failed: {type(e).__name__}: {e}") from e

    def score_yes_no(self, convs: Sequence[Conversation]) -> list[YesNo]:
        if not convs:
            return []
        params = self._vllm.SamplingParams(max_tokens=1, temperature=0.0, logprobs=self.config.top_logprobs)
        results = []
        for out in self._chat(convs, params):
            steps = out.outputs[0].logprobs if out.outputs else None
            try:
                results.append(yes_no_from_top_logprobs(top_from_vllm_logprobs(steps[0] if steps else None)))
            except BackendError as e:
                results.append(YesNo(0.0, 0.0, 0.0, ok=False, note=str(e)))
        return results

    def generate(
        self, convs: Sequence[Conversation], max_new_tokens: int = 64, temperature: float = 0.0, seed: int = 0
    ) -> list[str]:
        if not convs:
            return []
        params = self._vllm.SamplingParams(max_tokens=max_new_tokens, temperature=temperature, seed=seed)
        return [out.outputs[0].text if out.outputs else "" for out in self._chat(convs, params)]

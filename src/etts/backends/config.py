"""Typed configs of the VLM engines: `backend: {type: transformers|vllm|openai, ...}`.

Light module (no torch): `build()` imports the engine. Built engines are shared by config value,
so a reasoning verifier and a feedback advisor naming the same model load it once.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

from etts.backends.base import VLMBackend
from etts.config import ComponentConfig, knob, to_dict
from etts.registry import Registry

VLM_BACKENDS: Registry = Registry("VLM backend")

_SHARED: dict[str, VLMBackend] = {}


@dataclass
class VLMBackendConfig(ComponentConfig):
    """Base of engine configs.

    Attributes:
        share: reuse an already-built engine with an identical config.
    """

    registry = VLM_BACKENDS
    share: bool = True

    def _build(self) -> VLMBackend:  # pragma: no cover - abstract
        raise NotImplementedError

    def build(self, **context: Any) -> VLMBackend:
        """The engine (shared when `share` is true)."""
        if not self.share:
            return self._build()
        key = repr(sorted(to_dict(self).items()))
        if key not in _SHARED:
            _SHARED[key] = self._build()
        return _SHARED[key]


@VLM_BACKENDS.register("transformers")
@dataclass
class TransformersBackendConfig(VLMBackendConfig):
    """In-process transformers engine.

    Attributes:
        model: a model folder or hub name (`Qwen/Qwen2.5-VL-7B-Instruct`), or `tiny:<hidden>` for
            a random-initialised tiny Qwen2.5-VL built offline.
        device: `auto` (CUDA when available), `cpu`, `cuda`, `cuda:1`...
        dtype: weights dtype; `auto` is bfloat16 on CUDA and float32 on CPU.
        prefix_cache: encode a batch's shared prefix (prompt, images, history) once.
        max_batch: sequences per forward pass.
    """

    model: str = "Qwen/Qwen2.5-VL-7B-Instruct"
    device: str = "auto"
    dtype: Literal["auto", "float32", "bfloat16", "float16"] = "auto"
    prefix_cache: bool = True
    max_batch: int = knob(32, ge=1, doc="sequences per forward pass")

    def _build(self) -> VLMBackend:
        try:
            from etts.backends.transformers import TransformersBackend
        except ImportError as e:  # pragma: no cover - CI installs the extra
            from etts.backends.base import BackendUnavailable

            raise BackendUnavailable(f"the transformers engine needs `pip install 'etts[hf]'` ({e})") from e
        return TransformersBackend.from_pretrained(
            self.model, device=self.device, dtype=self.dtype, prefix_cache=self.prefix_cache, max_batch=self.max_batch
        )


@VLM_BACKENDS.register("vllm")
@dataclass
class VLLMBackendConfig(VLMBackendConfig):
    """vLLM offline engine with automatic prefix caching (GPU).

    Attributes:
        model: model folder or hub name.
        dtype: vLLM dtype (`auto`, `bfloat16`, `float16`).
        gpu_memory_utilization: fraction of GPU memory vLLM may take.
        max_model_len: context length limit (0: the model's).
        tensor_parallel_size: GPUs per model.
        max_images: images allowed per prompt (history + current + visual prompt).
        top_logprobs: log-probabilities returned for the answer token.
        enable_prefix_caching: reuse KV blocks of shared prefixes across requests.
    """

    model: str = "Qwen/Qwen2.5-VL-7B-Instruct"
    dtype: str = "auto"
    gpu_memory_utilization: float = knob(0.85, gt=0, le=1, doc="fraction of GPU memory for vLLM")
    max_model_len: int = knob(8192, ge=0, doc="context length (0: the model's)")
    tensor_parallel_size: int = knob(1, ge=1)
    max_images: int = knob(8, ge=1, doc="images per prompt")
    top_logprobs: int = knob(20, ge=1, le=20)
    enable_prefix_caching: bool = True

    def _build(self) -> VLMBackend:
        from etts.backends.vllm import VLLMBackend

        return VLLMBackend(self)


@VLM_BACKENDS.register("openai")
@dataclass
class OpenAIBackendConfig(VLMBackendConfig):
    """Any OpenAI-compatible chat-completions server (vLLM serve, SGLang, llama.cpp, `etts serve-vlm`).

    Attributes:
        base_url: the API root, e.g. `http://127.0.0.1:8000/v1`.
        model: the model name the server expects.
        api_key_env: environment variable holding the API key (empty: none sent).
        timeout_s: deadline of each attempt, from connecting to the last byte of the response.
        retries: extra attempts on connection errors, time-outs, 429 and 5xx.
        backoff_s: first retry delay; doubles each attempt.
        top_logprobs: log-probabilities requested for the answer token.
        concurrency: requests in flight at once.
        wait_notice_s: a request still waiting after this long logs a warning.
    """

    base_url: str = "http://127.0.0.1:8000/v1"
    model: str = "Qwen/Qwen2.5-VL-7B-Instruct"
    api_key_env: str = "OPENAI_API_KEY"
    timeout_s: float = knob(60.0, gt=0)
    retries: int = knob(3, ge=0)
    backoff_s: float = knob(0.5, ge=0)
    top_logprobs: int = knob(20, ge=1, le=20)
    concurrency: int = knob(8, ge=1)
    wait_notice_s: float = knob(10.0, gt=0)

    def _build(self) -> VLMBackend:
        import os

        from etts.backends.openai_http import OpenAIBackend

        return OpenAIBackend(
            self.base_url,
            self.model,
            api_key=os.environ.get(self.api_key_env) if self.api_key_env else None,
            timeout_s=self.timeout_s,
            retries=self.retries,
            backoff_s=self.backoff_s,
            top_logprobs=self.top_logprobs,
            concurrency=self.concurrency,
            wait_notice_s=self.wait_notice_s,
        )


def release_shared() -> None:
    """Closes and forgets every shared engine (tests, long-lived processes)."""
    for backend in _SHARED.values():
        backend.close()
    _SHARED.clear()

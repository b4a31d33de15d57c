"""The `openai` engine: any OpenAI-compatible chat-completions server, over httpx.

P(yes) is read from `top_logprobs` of the first generated token (`max_tokens=1`,
`temperature=0`). The server does the prefix caching (vLLM and SGLang do it by default).
Connection errors, 429 and 5xx are retried with exponential backoff; other failures raise
`BackendError` with a message that says what to check. `timeout_s` is a deadline for each whole
attempt (connect, send, and the full response), so a server that answers one byte at a time
cannot hold a request past it (`etts.backends.http_deadline`). A request that has waited
`wait_notice_s` logs a warning (and every retry logs why), so a server that hangs or is down
is visible on the console long before the last attempt gives up.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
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

_RETRY_STATUS = {408, 429, 500, 502, 503, 504}
log = logging.getLogger(__name__)


def parse_top_logprobs(body: Any) -> list[tuple[str, float]]:
    """(token, logprob) pairs of the first generated token of a chat-completions response.

    Raises:
        BackendError: when the response has no choices or no log-probabilities.
    """
    try:
        choice = body["choices"][0]
    except (KeyError, IndexError, TypeError):
        raise BackendError(f"malformed chat-completions response (no choices): {str(body)[:200]}") from None
    logprobs = choice.get("logprobs") if isinstance(choice, dict) else None
    content = logprobs.get("content") if isinstance(logprobs, dict) else None
    if not content:
        raise BackendError(
            "the server returned no logprobs; P(yes) needs `logprobs: true, top_logprobs: k` support "
            "(vLLM/SGLang serve it; for llama.cpp start the server with --n-probs)"
        )
    first = content[0]
    top = first.get("top_logprobs") or [{"token": first.get("token", ""), "logprob": first.get("logprob")}]
    try:
        return [(str(t["token"]), float(t["logprob"])) for t in top]
    except (KeyError, TypeError, ValueError):
        raise BackendError(f"malformed top_logprobs entry: {str(top)[:200]}") from None


def parse_text(body: Any) -> str:
    """The generated text of the first choice (empty when the server sent none)."""
    try:
        text = body["choices"][0]["message"].get("content")
    except (KeyError, IndexError, TypeError, AttributeError):
        raise BackendError(f"malformed chat-completions response: {str(body)[:200]}") from None
    return text if isinstance(text, str) else ""


class OpenAIBackend(VLMBackend):
    """Client of an OpenAI-compatible server.

    Args:
        base_url: API root (`http://host:port/v1`).
        model: model name sent with each request.
        api_key: bearer token, if the server wants one.
        timeout_s: deadline of each attempt, from connecting to the last byte of the response.
        retries: extra attempts for transient failures.
        backoff_s: first retry delay (doubles).
        top_logprobs: k for the answer token.
        concurrency: parallel requests per batch.
        wait_notice_s: seconds a request may wait before a warning says so.
    """

    name = "openai"

    def __init__(
        self,
        base_url: str,
        model: str,
        api_key: str | None = None,
        timeout_s: float = 60.0,
        retries: int = 3,
        backoff_s: float = 0.5,
        top_logprobs: int = 20,
        concurrency: int = 8,
        wait_notice_s: float = 10.0,
    ) -> None:
        try:
            import httpx

            from etts.backends.http_deadline import DeadlineTransport
        except ImportError as e:  # pragma: no cover - CI installs the extra
            raise BackendUnavailable("the openai engine needs `pip install 'etts[openai]'`") from e
        self._httpx = httpx
        self.base_url = base_url.rstrip("/")
        self.model = model
        self.retries = retries
        self.backoff_s = backoff_s
        self.top_logprobs = top_logprobs
        self.concurrency = concurrency
        self.timeout_s = timeout_s
        self.wait_notice_s = wait_notice_s
        headers = {"Authorization": f"Bearer {api_key}"} if api_key else {}
        self._transport = DeadlineTransport(max_connections=max(concurrency, 1))
        self._client = httpx.Client(timeout=timeout_s, headers=headers, transport=self._transport)

    def _post(self, payload: dict[str, Any]) -> Any:
        url = f"{self.base_url}/chat/completions"
        httpx = self._httpx
        delay, last = self.backoff_s, ""
        attempts = self.retries + 1
        for attempt in range(attempts):
            if attempt:
                log.warning("etts: %s; retrying in %.1f s (attempt %d of %d)", last, delay, attempt + 1, attempts)
                time.sleep(delay)
                delay *= 2
            notice = threading.Timer(self.wait_notice_s, log.warning, (
                "etts: still waiting for %s after %g s (attempt %d of %d, time-out %g s per attempt)",
                url, self.wait_notice_s, attempt + 1, attempts, self.timeout_s))
            notice.daemon = True
            notice.start()
            try:
                with self._transport.deadline(self.timeout_s):
                    resp = self._client.post(url, json=payload)
            except (httpx.ConnectError, httpx.ConnectTimeout) as e:
                last = f"cannot reach the server at {self.base_url} ({type(e).__name__}); is it running?"
                continue
            except httpx.TimeoutException as e:
                last = f"request to {url} timed out after {self.timeout_s:g} s ({type(e).__name__})"
                continue
            except httpx.HTTPError as e:
                raise BackendError(f"request to {url} failed: {e}") from None
            finally:
                notice.cancel()
            if resp.status_code in _RETRY_STATUS:
                last = f"server answered HTTP {resp.status_code}: {resp.text[:200]}"
                continue
            if resp.status_code >= 400:
                raise BackendError(f"server answered HTTP {resp.status_code}: {resp.text[:300]}")
            try:
                return resp.json()
            except ValueError:
                raise BackendError(f"server sent a non-JSON response: {resp.text[:200]!r}") from None
        raise BackendError(f"{last} (after {self.retries + 1} attempts)")

    def _map(self, fn: Any, items: Sequence[Any]) -> list[Any]:
        if len(items) <= 1 or self.concurrency <= 1:
            return [fn(x) for x in items]
        with ThreadPoolExecutor(max_workers=min(self.concurrency, len(items))) as pool:
            return list(pool.map(fn, items))

    def _score_one(self, conv: Conversation) -> YesNo:
        body = self._post(
            {
                "model": self.model,
                "messages": to_openai_messages(conv),
                "max_tokens": 1,
                "temperature": 0.0,
                "logprobs": True,
                "top_logprobs": self.top_logprobs,
            }
        )
        return yes_no_from_top_logprobs(parse_top_logprobs(body))

    def score_yes_no(self, convs: Sequence[Conversation]) -> list[YesNo]:
        for c in convs:  # validate every image before sending anything
            to_openai_messages(c)
        return self._map(self._score_one, list(convs))

    def generate(
        self, convs: Sequence[Conversation], max_new_tokens: int = 64, temperature: float = 0.0, seed: int = 0
    ) -> list[str]:
        def one(item: tuple[int, Conversation]) -> str:
            i, conv = item
            payload = {
                "model": self.model,
                "messages": to_openai_messages(conv),
                "max_tokens": max_new_tokens,
                "temperature": temperature,
                "seed": seed + i,
            }
            return parse_text(self._post(payload))

        return self._map(one, list(enumerate(convs)))

    def close(self) -> None:
        self._client.close()

"""`etts serve-vlm`: a small OpenAI-compatible chat-completions server over the transformers engine.

For CPU users and tests: it serves a local model folder (or `tiny:<hidden>`) on loopback with
`POST /v1/chat/completions` (text and base64 `image_url` parts, `max_tokens`, `temperature`,
`seed`, `logprobs`, `top_logprobs` <= 20), `GET /v1/models` and `GET /health`. One request runs
at a time. Not a production server: use vLLM or SGLang on GPUs.

Another `--host` than loopback needs `--api-key` (clients send `Authorization: Bearer <key>`, as
the `openai` engine does from `api_key_env`). A request body must arrive whole within
`--body-timeout` seconds (30) and be at most `MAX_BODY_BYTES`; numbers must be finite JSON
numbers (no `NaN` or `Infinity`).

    etts serve-vlm --model tiny:64 --port 8000
    # verifier: {type: vlm, backend: {type: openai, base_url: http://127.0.0.1:8000/v1, model: tiny:64}}
"""

from __future__ import annotations

import json
import math
import os
import sys
import threading
import time
import uuid
from dataclasses import dataclass
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

from etts.backends.base import Conversation, ImageTypeError, Message, data_url_to_image
from etts.command import parse_command
from etts.config import knob
from etts.serve.access import bind_error, check_exposure, key_matches

#: The largest request body accepted (HTTP 413 beyond it).
MAX_BODY_BYTES = 64 * 2**20
#: Seconds a request body may take to arrive whole (HTTP 408 beyond it).
BODY_TIMEOUT_S = 30.0


@dataclass
class VLMServeConfig:
    """`etts serve-vlm` (flags, `--config FILE.yaml` or `--set`)."""

    model: str = knob("tiny:64", doc="model folder, hub name or tiny:<hidden>")
    name: str = knob("", doc="model name reported to clients (default: --model)")
    host: str = knob("127.0.0.1", doc="bind address (default loopback; others need an API key)")
    port: int = knob(8000, ge=0, le=65535, doc="TCP port, 0-65535 (0 picks a free port; default 8000)")
    api_key: str | None = knob(None, doc="required 'Authorization: Bearer <key>' (default $ETTS_API_KEY)")
    body_timeout: float = knob(BODY_TIMEOUT_S, gt=0, doc=f"seconds a request body may take to arrive (default {BODY_TIMEOUT_S:g})")
    device: str = knob("cpu", doc="torch device of the model")


class RequestError(ValueError):
    """A malformed request (answered with HTTP 400)."""


def parse_messages(raw: Any) -> Conversation:
    """OpenAI `messages` -> a Conversation; raises RequestError naming the bad part."""
    if not isinstance(raw, list) or not raw:
        raise RequestError("'messages' must be a non-empty list")
    out = []
    for i, msg in enumerate(raw):
        if not isinstance(msg, dict) or msg.get("role") not in ("system", "user", "assistant"):
            raise RequestError(f"messages[{i}] must have role system|user|assistant")
        content = msg.get("content")
        if isinstance(content, str):
            out.append(Message(msg["role"], (content,)))
            continue
        if not isinstance(content, list):
            raise RequestError(f"messages[{i}].content must be a string or a list of parts")
        parts: list[Any] = []
        for j, part in enumerate(content):
            kind = part.get("type") if isinstance(part, dict) else None
            if kind == "text" and isinstance(part.get("text"), str):
                parts.append(part["text"])
            elif kind == "image_url":
                url: Any = part.get("image_url")
                url = url.get("url") if isinstance(url, dict) else url
                try:
                    parts.append(data_url_to_image(url))
                except ImageTypeError as e:
                    raise RequestError(f"messages[{i}].content[{j}]: {e}") from None
            else:
                raise RequestError(f"messages[{i}].content[{j}] must be a text or image_url part")
        out.append(Message(msg["role"], tuple(parts)))
    return out


class VLMServer:
    """Owns the engine and answers chat-completions requests (one at a time)."""

    def __init__(self, backend: Any, model_name: str) -> None:
        self.backend = backend
        self.model_name = model_name
        self._lock = threading.Lock()

    def _int(self, body: dict[str, Any], key: str, default: int, lo: int, hi: int) -> int:
        value = body.get(key, default)
        if value is None:
            return default
        if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
            raise RequestError(f"'{key}' must be an integer in [{lo}, {hi}]")
        return value

    def complete(self, body: Any) -> dict[str, Any]:
        import torch

        if not isinstance(body, dict):
            raise RequestError("the request body must be a JSON object")
        conv = parse_messages(body.get("messages"))
        max_tokens = self._int(body, "max_completion_tokens", self._int(body, "max_tokens", 16, 1, 4096), 1, 4096)
        top_k = self._int(body, "top_logprobs", 0, 0, 20)
        seed = self._int(body, "seed", 0, 0, 2**63 - 1)
        temperature = body.get("temperature", 1.0)
        if (isinstance(temperature, bool) or not isinstance(temperature, int | float)
                or not math.isfinite(temperature) or temperature < 0):
            raise RequestError("'temperature' must be a finite number >= 0")
        tok = self.backend.tokenizer
        with self._lock:
            new, logits = self.backend.generate_ids([conv], max_tokens, float(temperature), seed)
        ids = new[0].tolist()
        eos = tok.eos_token_id
        finish = "stop" if eos in ids else "length"
        ids = ids[: ids.index(eos)] if eos in ids else ids
        choice: dict[str, Any] = {
            "index": 0,
            "message": {"role": "assistant", "content": tok.decode(ids, skip_special_tokens=True)},
            "finish_reason": finish,
            "logprobs": None,
        }
        if body.get("logprobs"):
            entries = []
            for step, tid in enumerate(ids or new[0].tolist()[:1]):
                lp = torch.log_softmax(logits[step][0].float(), dim=-1)
                top = torch.topk(lp, k=max(top_k, 1))
                entries.append(
                    {
                        "token": tok.decode([tid]),
                        "logprob": float(lp[tid]),
                        "top_logprobs": [
                            {"token": tok.decode([int(i)]), "logprob": float(v)}
                            for v, i in zip(top.values.tolist(), top.indices.tolist(), strict=True)
                        ][:top_k],
                    }
                )
            choice["logprobs"] = {"content": entries}
        return {
            "id": f"chatcmpl-{uuid.uuid4().hex[:12]}",
            "object": "chat.completion",
            "created": int(time.time()),
            "model": self.model_name,
            "choices": [choice],
            "usage": {"completion_tokens": len(ids)},
        }


class BodyError(Exception):
    """A request body that cannot be read: `status` is the HTTP answer."""

    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status = status


def _no_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a JSON number")


def parse_body(data: bytes) -> Any:
    """The JSON of a request body; NaN and Infinity (which `json` accepts) are refused."""
    return json.loads(data or b"null", parse_constant=_no_constant)


def _handler(server: VLMServer, api_key: str | None, body_timeout: float) -> type[BaseHTTPRequestHandler]:
    class Handler(BaseHTTPRequestHandler):
        timeout = body_timeout  # each read of a request line, header or an idle keep-alive connection

        def _send(self, code: int, payload: Any) -> None:
            data = json.dumps(payload).encode()
            self.send_response(code)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(data)))
            self.end_headers()
            self.wfile.write(data)

        def _error(self, code: int, message: str) -> None:
            self._send(code, {"error": {"message": message, "type": "invalid_request_error", "code": code}})

        def _authorized(self) -> bool:
            if api_key is None or key_matches(self.headers.get("Authorization", ""), "Bearer", api_key):
                return True
            self._error(401, "missing or wrong 'Authorization: Bearer <key>'")
            return False

        def _read_body(self) -> bytes:
            """The body, whole within `body_timeout` seconds however slowly it is sent."""
            try:
                length = int(self.headers.get("Content-Length", "0"))
            except ValueError:
                raise BodyError(400, "Content-Length must be a whole number") from None
            if not 0 <= length <= MAX_BODY_BYTES:
                raise BodyError(413, f"the request body must be at most {MAX_BODY_BYTES} bytes")
            deadline, chunks, got = time.monotonic() + body_timeout, [], 0
            while got < length:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise BodyError(408, f"the request body did not arrive within {body_timeout:g} s")
                self.connection.settimeout(left)
                try:
                    chunk = self.rfile.read1(min(length - got, 2**20))
                except TimeoutError:
                    raise BodyError(408, f"the request body did not arrive within {body_timeout:g} s") from None
                finally:
                    self.connection.settimeout(body_timeout)
                if not chunk:
                    raise BodyError(400, "the client closed the connection mid-body")
                chunks.append(chunk)
                got += len(chunk)
            return b"".join(chunks)

        def do_GET(self) -> None:
            if self.path.rstrip("/") in ("/health", "/v1/health"):
                self._send(200, {"status": "ok"})
            elif not self._authorized():
                return
            elif self.path.rstrip("/") == "/v1/models":
                self._send(200, {"object": "list", "data": [{"id": server.model_name, "object": "model"}]})
            else:
                self._error(404, f"no route {self.path}")

        def do_POST(self) -> None:
            if not self._authorized():
                return
            if self.path.rstrip("/") != "/v1/chat/completions":
                self._error(404, f"no route {self.path}")
                return
            try:
                body = parse_body(self._read_body())
                self._send(200, server.complete(body))
            except BodyError as e:
                self.close_connection = True  # what is left of the body is not read
                self._error(e.status, str(e))
            except (ValueError, UnicodeDecodeError) as e:
                self._error(400, f"the request body is not valid JSON ({e})")
            except RequestError as e:
                self._error(400, str(e))
            except Exception as e:  # a model failure must not kill the server
                self._error(500, f"{type(e).__name__}: {e}")

        def log_message(self, format: str, *args: Any) -> None:
            pass

    return Handler


def serve(backend: Any, model_name: str, host: str = "127.0.0.1", port: int = 0, api_key: str | None = None,
          body_timeout: float = BODY_TIMEOUT_S) -> ThreadingHTTPServer:
    """Starts the server in a daemon thread; returns it (`server_address` has the bound port).

    Raises:
        ValueError: `host` is not loopback and there is no `api_key`, or `body_timeout` is not > 0.
    """
    check_exposure(host, api_key, "the model server")
    if not (math.isfinite(body_timeout) and body_timeout > 0):
        raise ValueError(f"body_timeout must be a finite number of seconds > 0, got {body_timeout}")
    httpd = ThreadingHTTPServer((host, port), _handler(VLMServer(backend, model_name), api_key or None, body_timeout))
    httpd.daemon_threads = True
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    return httpd


def serve_args(argv: list[str]) -> VLMServeConfig:
    """`etts serve-vlm`'s settings from its arguments; exits 2 naming a bad key or value."""
    return parse_command("etts serve-vlm", (__doc__ or "").split("\n\n")[0], VLMServeConfig, argv)


def main(argv: list[str]) -> int:
    """`etts serve-vlm`: serve a model until interrupted."""
    args = serve_args(argv)
    api_key = os.environ.get("ETTS_API_KEY") if args.api_key is None else args.api_key
    try:
        check_exposure(args.host, api_key, "the model server")
        if msg := bind_error(args.host, args.port):
            raise ValueError(msg)
    except ValueError as e:
        print(f"etts serve-vlm: error: {e}", file=sys.stderr)
        return 2
    from etts.backends.transformers import TransformersBackend

    backend = TransformersBackend.from_pretrained(args.model, device=args.device)
    httpd = serve(backend, args.name or args.model, args.host, args.port, api_key or None, args.body_timeout)
    host, port = str(httpd.server_address[0]), int(httpd.server_address[1])
    print(f"etts serve-vlm: listening on http://{host}:{port}/v1 (model {args.name or args.model})", flush=True)
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        httpd.shutdown()
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main(sys.argv[1:]))

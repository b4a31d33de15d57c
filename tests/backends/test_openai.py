"""The `openai` engine against a real `etts serve-vlm` process on loopback, and its error paths."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import httpx
import numpy as np
import pytest

from etts.backends.base import BackendError, ImageTypeError, image_to_data_url, user
from etts.backends.openai_http import OpenAIBackend
from etts.backends.transformers import TransformersBackend
from etts.models.tiny import build_tiny_vlm, save_tiny
from tests.backends.helpers import image, teach_yes_no, verifier_convs


def _start_server(folder: str) -> tuple[subprocess.Popen, str]:
    cmd = [sys.executable, "-m", "etts.serve.vlm", "--model", folder, "--port", "0", "--name", "tiny"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.append(proc.stdout.readline()), daemon=True)  # type: ignore[union-attr]
    reader.start()
    reader.join(timeout=120)
    if not lines or "listening on" not in lines[0]:
        proc.kill()
        raise RuntimeError(f"serve-vlm did not start: {lines}")
    return proc, lines[0].split("listening on ", 1)[1].split()[0]


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    model, processor = build_tiny_vlm(hidden=32, seed=11)
    teach_yes_no(model, processor)
    folder = str(save_tiny(model, processor, tmp_path_factory.mktemp("served") / "tiny"))
    proc, url = _start_server(folder)
    try:
        yield url, TransformersBackend(model, processor)
    finally:
        proc.terminate()
        proc.wait(timeout=20)


def test_p_yes_over_http_equals_in_process(served):
    url, local = served
    remote = OpenAIBackend(url, "tiny", retries=0, concurrency=3)
    convs = verifier_convs(3)
    got = remote.score_yes_no(convs)
    want = local.score_yes_no(convs, use_prefix=False)
    assert all(a.ok for a in got)
    np.testing.assert_allclose([a.p_yes for a in got], [a.p_yes for a in want], atol=1e-4)
    assert np.all((remote.p_yes(convs) > 0) & (remote.p_yes(convs) < 1))
    remote.close()


def test_generation_over_http_returns_the_models_text(served):
    url, local = served
    remote = OpenAIBackend(url, "tiny", retries=0)
    convs = verifier_convs(2, with_suffix_image=False)
    texts = remote.generate(convs, max_new_tokens=5, temperature=0.0)
    assert all(isinstance(t, str) for t in texts)
    assert texts == local.generate(convs, max_new_tokens=5)


def test_server_rejects_bad_requests(served):
    url, _ = served
    with httpx.Client(timeout=30) as c:
        assert c.get(url + "/models").json()["data"][0]["id"] == "tiny"
        bad = c.post(url + "/chat/completions", content=b"{not json")
        assert bad.status_code == 400 and "JSON" in bad.json()["error"]["message"]
        remote_img = {"type": "image_url", "image_url": {"url": "http://example.com/x.png"}}
        r = c.post(url + "/chat/completions", json={"messages": [{"role": "user", "content": [remote_img]}]})
        assert r.status_code == 400 and "remote URLs" in r.json()["error"]["message"]
        r = c.post(url + "/chat/completions", json={"messages": [{"role": "user", "content": "hi"}], "top_logprobs": 99})
        assert r.status_code == 400 and "top_logprobs" in r.json()["error"]["message"]
    remote = OpenAIBackend(url, "tiny", retries=0)
    with pytest.raises(BackendError, match="HTTP 400"):
        remote._post({"messages": []})


def test_server_down_is_a_clear_error():
    remote = OpenAIBackend("http://127.0.0.1:9/v1", "m", retries=2, backoff_s=0.01, timeout_s=2)
    t0 = time.perf_counter()
    with pytest.raises(BackendError, match=r"cannot reach the server at http://127.0.0.1:9/v1.*after 3 attempts"):
        remote.score_yes_no([[user("hi")]])
    assert time.perf_counter() - t0 < 10


def test_wrong_image_type_fails_before_any_request():
    remote = OpenAIBackend("http://127.0.0.1:9/v1", "m", retries=0)
    with pytest.raises(ImageTypeError):
        remote.score_yes_no([[user("look", np.zeros((4, 4), np.uint8))]])


class _Scripted:
    """A loopback server answering from a script of (status, body) — only to test our client."""

    def __init__(self, script: list[tuple[int, bytes]]) -> None:
        self.script, self.hits = list(script), 0
        outer = self

        class H(BaseHTTPRequestHandler):
            def do_POST(self):
                self.rfile.read(int(self.headers.get("Content-Length", "0")))
                status, body = outer.script[min(outer.hits, len(outer.script) - 1)]
                outer.hits += 1
                self.send_response(status)
                self.send_header("Content-Length", str(len(body)))
                self.end_headers()
                self.wfile.write(body)

            def log_message(self, *a):
                pass

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), H)
        threading.Thread(target=self.httpd.serve_forever, daemon=True).start()
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}/v1"

    def close(self):
        self.httpd.shutdown()


def _body(top=None, content="yes"):
    lp = None if top is None else {"content": [{"token": content, "logprob": -0.1, "top_logprobs": top}]}
    return json.dumps({"choices": [{"message": {"content": content}, "logprobs": lp}]}).encode()


@pytest.mark.parametrize(
    "script, match",
    [
        ([(200, b"<html>oops</html>")], "non-JSON"),
        ([(200, _body(None))], "no logprobs"),
        ([(200, b'{"choices": []}')], "no choices"),
        ([(200, _body([{"tok": "yes"}]))], "malformed top_logprobs"),
        ([(400, b'{"error": {"message": "model not found"}}')], "model not found"),
        ([(503, b"busy")], r"HTTP 503.*after 2 attempts"),
    ],
)
def test_malformed_responses_raise_backend_errors(script, match):
    srv = _Scripted(script)
    try:
        with pytest.raises(BackendError, match=match):
            OpenAIBackend(srv.url, "m", retries=1, backoff_s=0.01).score_yes_no([[user("hi")]])
    finally:
        srv.close()


def test_retry_after_transient_error_then_success():
    top = [{"token": "yes", "logprob": float(np.log(0.6))}, {"token": "No", "logprob": float(np.log(0.2))}]
    srv = _Scripted([(503, b"warming up"), (200, _body(top))])
    try:
        [r] = OpenAIBackend(srv.url, "m", retries=2, backoff_s=0.01).score_yes_no([[user("hi", image(0))]])
        assert r.ok and r.p_yes == pytest.approx(0.75) and srv.hits == 2
    finally:
        srv.close()


def test_top_logprobs_without_answer_tokens_score_as_failure():
    srv = _Scripted([(200, _body([{"token": "maybe", "logprob": -0.2}]))])
    try:
        [r] = OpenAIBackend(srv.url, "m", retries=0).score_yes_no([[user("hi")]])
        assert not r.ok and r.p_yes == 0.0
    finally:
        srv.close()


def test_data_url_is_what_the_server_decodes():
    img = image(3, 10)
    from etts.serve.vlm import parse_messages

    conv = parse_messages([{"role": "user", "content": [{"type": "text", "text": "a"},
                            {"type": "image_url", "image_url": {"url": image_to_data_url(img)}}]}])
    np.testing.assert_array_equal(conv[0].content[1], img)


def test_a_request_that_waits_says_so_and_each_retry_says_why(caplog):
    top = [{"token": "yes", "logprob": -0.1}]
    srv = _Scripted([(503, b"warming up"), (200, _body(top))])
    slow = srv.httpd.RequestHandlerClass.do_POST

    def delayed(handler):
        time.sleep(0.6)
        slow(handler)

    srv.httpd.RequestHandlerClass.do_POST = delayed
    try:
        with caplog.at_level("WARNING", logger="etts.backends.openai_http"):
            [r] = OpenAIBackend(srv.url, "m", retries=2, backoff_s=0.01, wait_notice_s=0.2).score_yes_no([[user("hi")]])
        assert r.ok
        lines = [rec.getMessage() for rec in caplog.records]
        assert any(f"still waiting for {srv.url}/chat/completions after 0.2 s (attempt 1 of 3" in ln for ln in lines)
        assert any("server answered HTTP 503: warming up; retrying in 0.0 s (attempt 2 of 3)" in ln for ln in lines)
    finally:
        srv.close()


class _Dripping:
    """A loopback server that reads a request, then answers one byte every `every` seconds (at
    most `limit` bytes): each read finds data, so only a whole-request deadline ends the wait."""

    def __init__(self, headers_first: bool, every: float = 0.1, limit: int = 80) -> None:
        import socket

        self.headers_first, self.every, self.limit = headers_first, every, limit
        self.stop, self.connections = threading.Event(), 0
        self.sock = socket.create_server(("127.0.0.1", 0))
        self.sock.settimeout(0.1)
        self.url = f"http://127.0.0.1:{self.sock.getsockname()[1]}/v1"
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        while not self.stop.is_set():
            try:
                conn, _ = self.sock.accept()
            except OSError:
                continue
            self.connections += 1
            threading.Thread(target=self._answer, args=(conn,), daemon=True).start()

    def _answer(self, conn) -> None:
        head = b"HTTP/1.1 200 OK\r\nContent-Type: application/json\r\nContent-Length: 1000\r\n\r\n"
        with conn:
            conn.settimeout(2)
            data = b""
            while b"\r\n\r\n" not in data:
                data += conn.recv(65536)
            if self.headers_first:
                conn.sendall(head)
                head = b""
            for byte in (head + b" " * 1000)[: self.limit]:
                if self.stop.wait(self.every):
                    return
                try:
                    conn.sendall(bytes([byte]))
                except OSError:
                    return

    def close(self) -> None:
        self.stop.set()
        self.sock.close()


@pytest.mark.faults
@pytest.mark.parametrize("headers_first", [True, False], ids=["slow-body", "slow-headers"])
def test_timeout_is_a_deadline_for_the_whole_request(headers_first):
    srv = _Dripping(headers_first)
    try:
        backend = OpenAIBackend(srv.url, "m", timeout_s=0.5, retries=1, backoff_s=0.01)
        t0 = time.monotonic()
        with pytest.raises(BackendError, match=r"timed out after 0\.5 s .*\(after 2 attempts\)"):
            backend.score_yes_no([[user("hi")]])
        assert time.monotonic() - t0 < 2.0 and srv.connections == 2
        backend.close()
    finally:
        srv.close()


def test_requests_after_a_deadline_are_not_cut_short():
    top = [{"token": "yes", "logprob": -0.1}]
    srv = _Scripted([(200, _body(top))])
    try:
        backend = OpenAIBackend(srv.url, "m", timeout_s=0.3, retries=0)
        for _ in range(3):  # the connection is reused; each request gets its own deadline
            [r] = backend.score_yes_no([[user("hi")]])
            assert r.ok
            time.sleep(0.35)
        backend.close()
    finally:
        srv.close()

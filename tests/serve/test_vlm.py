"""`etts serve-vlm`'s own defences, without a model: access, request values, slow bodies."""

from __future__ import annotations

import json
import socket
import time
import urllib.error
import urllib.request

import pytest

from etts.serve.vlm import main, serve

pytestmark = pytest.mark.faults


class _NoModel:
    """A backend that must not be reached: every request here is refused before generation."""

    @property
    def tokenizer(self):
        raise AssertionError("the request reached the model")


@pytest.fixture
def server():
    httpd = serve(_NoModel(), "m", port=0, api_key="s3cret", body_timeout=0.5)
    try:
        yield f"http://127.0.0.1:{httpd.server_address[1]}"
    finally:
        httpd.shutdown()
        httpd.server_close()


def _post(url: str, body: bytes, key: str | None = "s3cret") -> tuple[int, str]:
    headers = {"Content-Type": "application/json", **({"Authorization": f"Bearer {key}"} if key else {})}
    req = urllib.request.Request(f"{url}/v1/chat/completions", data=body, headers=headers)
    try:
        with urllib.request.urlopen(req, timeout=5) as r:
            return r.status, r.read().decode()
    except urllib.error.HTTPError as e:
        return e.code, json.loads(e.read())["error"]["message"]


def test_off_loopback_needs_an_api_key(capsys):
    with pytest.raises(ValueError, match="binding to '0.0.0.0' exposes the model server beyond this machine"):
        serve(_NoModel(), "m", host="0.0.0.0", port=0)
    assert main(["--host", "0.0.0.0", "--api-key", ""]) == 2
    assert "set an API key (--api-key or ETTS_API_KEY)" in capsys.readouterr().err


def test_a_wrong_or_missing_key_is_401_and_health_stays_open(server):
    chat = json.dumps({"messages": [{"role": "user", "content": "hi"}]}).encode()
    for key in (None, "wrong"):
        assert _post(server, chat, key) == (401, "missing or wrong 'Authorization: Bearer <key>'")
    with urllib.request.urlopen(f"{server}/health", timeout=5) as r:
        assert r.status == 200


@pytest.mark.parametrize("temperature", ["NaN", "Infinity", "-Infinity", "1e999"])
def test_a_non_finite_temperature_is_400(server, temperature):
    body = f'{{"messages": [{{"role": "user", "content": "hi"}}], "temperature": {temperature}}}'.encode()
    status, message = _post(server, body)
    assert status == 400 and ("is not a JSON number" in message or "must be a finite number" in message)


def test_a_slow_request_body_is_cut_off_at_the_body_timeout(server):
    port = int(server.rsplit(":", 1)[1])
    with socket.create_connection(("127.0.0.1", port), timeout=5) as s:
        s.sendall(b"POST /v1/chat/completions HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer s3cret\r\n"
                  b"Content-Length: 200\r\n\r\n")
        t0 = time.monotonic()
        s.settimeout(0.05)
        reply = b""
        for _ in range(100):  # one byte every 0.05 s: each read finds data, the whole body never comes
            try:
                s.sendall(b" ")
                reply += s.recv(4096)
            except (TimeoutError, OSError):
                pass
            if reply:
                break
        elapsed = time.monotonic() - t0
        s.settimeout(2.0)
        while chunk := s.recv(4096):  # the body may come after the status line: read to the close
            reply += chunk
        assert reply.startswith(b"HTTP/1.0 408") and b"did not arrive within 0.5 s" in reply
        assert elapsed < 3.0  # cut off near 0.5 s, with room for a loaded machine


def test_a_body_past_the_size_cap_is_413(server):
    port = int(server.rsplit(":", 1)[1])
    with socket.create_connection(("127.0.0.1", port), timeout=5) as s:
        s.sendall(b"POST /v1/chat/completions HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer s3cret\r\n"
                  b"Content-Length: 999999999999\r\n\r\n")
        assert s.recv(4096).startswith(b"HTTP/1.0 413")


def test_a_port_in_use_or_out_of_range_is_one_line_and_exit_2(capsys):
    with socket.create_server(("127.0.0.1", 0)) as taken:
        port = taken.getsockname()[1]
        assert main(["--port", str(port)]) == 2
    assert f"127.0.0.1:{port} is in use by another process" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        main(["--port", "99999"])
    assert e.value.code == 2


def test_settings_take_set_and_a_bad_one_is_one_line_and_exit_2(capsys, monkeypatch):
    from etts.serve.vlm import serve_args

    monkeypatch.delenv("ETTS_API_KEY", raising=False)
    cfg = serve_args(["--model", "tiny:32", "--set", "port=0", "--set", "body_timeout=2.5", "--api-key", ""])
    assert (cfg.model, cfg.port, cfg.body_timeout, cfg.api_key, cfg.name) == ("tiny:32", 0, 2.5, "", "")
    assert serve_args([]).api_key is None  # None: $ETTS_API_KEY at start
    for argv, message in [(["--set", "body_timeout=0"], "body_timeout must be in (0, inf), got 0"),
                          (["--set", "prot=1"], "unknown key 'prot'; did you mean 'port'?")]:
        with pytest.raises(SystemExit) as e:
            main(argv)
        err = capsys.readouterr().err
        assert e.value.code == 2 and message in err and err.count("\n") == 1, err


def test_the_api_key_defaults_to_the_environment(monkeypatch, capsys):
    monkeypatch.setenv("ETTS_API_KEY", "")
    assert main(["--host", "0.0.0.0"]) == 2  # an empty key from the environment is none
    assert "set an API key" in capsys.readouterr().err

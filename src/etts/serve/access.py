"""Who may reach a server and where it listens: loopback is open, any other bind address needs an
API key; a port in use or out of range is a message with the fix."""

from __future__ import annotations

import argparse
import errno
import hmac
import ipaddress
import socket


def is_loopback(host: str) -> bool:
    """True for `localhost` and loopback addresses (127.0.0.0/8, ::1)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def check_exposure(host: str, api_key: str | None, what: str) -> None:
    """Raises ValueError when binding `host` would expose `what` beyond this machine without a key."""
    if not is_loopback(host) and not api_key:
        raise ValueError(f"binding to {host!r} exposes {what} beyond this machine: "
                         "set an API key (--api-key or ETTS_API_KEY)")


def key_matches(header: str, scheme: str, key: str) -> bool:
    """Whether an `Authorization` header value is `<scheme> <key>` (compared in constant time)."""
    return hmac.compare_digest(header.encode(), f"{scheme} {key}".encode())


def port_number(text: str) -> int:
    """argparse type of `--port`: a whole number in 0-65535."""
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number, got {text!r}") from None
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"must be in 0-65535, got {port}")
    return port


def bind_error(host: str, port: int) -> str | None:
    """Why (host, port) cannot be listened on, as a message with the fix, or None when it can."""
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)
    except OSError as e:
        return f"cannot resolve --host {host!r} ({e.strerror or e}); give an address of this machine"
    for family, kind, proto, _, addr in infos:
        with socket.socket(family, kind, proto) as s:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as the server binds
            try:
                s.bind(addr)
            except OSError as e:
                return bind_message(host, port, e)
    return None


def bind_message(host: str, port: int, e: OSError) -> str:
    """Why binding (host, port) failed with `e`, and the fix."""
    if e.errno == errno.EADDRINUSE:
        return f"{host}:{port} is in use by another process; pick another --port (0: any free port) or stop that process"
    if e.errno in (errno.EACCES, errno.EPERM):
        return f"not allowed to listen on {host}:{port} ({e.strerror}); ports below 1024 need privileges: pick another --port"
    if e.errno == errno.EADDRNOTAVAIL:
        return f"cannot listen on {host}:{port}: {host} is not an address of this machine; check --host"
    return f"cannot listen on {host}:{port} ({e.strerror or e}); check --host and --port"

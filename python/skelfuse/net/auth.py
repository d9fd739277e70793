"""Who may talk to the server: loopback by default, a shared token (or CURVE keys, :mod:`.curve`)
when bound to the network.

With a token, a capture node sends ``[frame, HMAC-SHA256(token, frame)]``; the server checks the tag
in constant time. Without one, a server bound to anything but loopback refuses to start.
"""

from __future__ import annotations

import hashlib
import hmac
import ipaddress
import os
from urllib.parse import urlparse

from ..errors import InputValueError

#: Environment variable read when ``--token`` is not given (keeps the token out of ``ps`` output).
TOKEN_ENV = "SKELFUSE_TOKEN"
TAG_BYTES = 32
#: Shortest token accepted (16 characters ≈ 96 bits when random).
MIN_TOKEN_CHARS = 16


def resolve_token(token: str | None) -> bytes | None:
    """The token from the argument or ``$SKELFUSE_TOKEN``, as bytes; None when neither is set."""
    value = token if token is not None else os.environ.get(TOKEN_ENV)
    if value is None or value == "":
        return None
    if len(value) < MIN_TOKEN_CHARS:
        raise InputValueError(f"token: at least {MIN_TOKEN_CHARS} characters, got {len(value)} (make one with: python -c 'import secrets; print(secrets.token_hex(16))')")
    return value.encode()


def tag(token: bytes, frame: bytes) -> bytes:
    """HMAC-SHA256 of ``frame`` under ``token`` (32 bytes)."""
    return hmac.new(token, frame, hashlib.sha256).digest()


def verify(token: bytes, frame: bytes, received_tag: bytes) -> bool:
    """True when ``received_tag`` authenticates ``frame``."""
    return len(received_tag) == TAG_BYTES and hmac.compare_digest(tag(token, frame), received_tag)


def is_loopback(endpoint: str) -> bool:
    """True for ``tcp://127.x.x.x:PORT``, ``tcp://[::1]:PORT``, ``tcp://localhost:PORT``, ``ipc://`` and ``inproc://``."""
    if endpoint.startswith(("ipc://", "inproc://")):
        return True
    parsed = urlparse(endpoint)
    if parsed.scheme != "tcp" or not parsed.hostname:
        raise InputValueError(f"endpoint {endpoint!r}: expected tcp://HOST:PORT (or ipc://PATH)")
    if parsed.hostname == "localhost":
        return True
    try:
        return ipaddress.ip_address(parsed.hostname).is_loopback
    except ValueError:
        return False  # an interface name or host name: treat as the network


def check_bind_allowed(endpoint: str, token: bytes | None, curve: bool = False) -> None:
    """Refuse to bind a non-loopback ``endpoint`` unless nodes authenticate (token or CURVE; DESIGN §7)."""
    if not is_loopback(endpoint) and token is None and not curve:
        raise InputValueError(
            f"refusing to bind {endpoint}: it is not a loopback address, so capture nodes must authenticate; "
            f"give --token (or set ${TOKEN_ENV}) on the server and on every capture node, or --curve-keys"
        )

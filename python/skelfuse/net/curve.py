"""ZeroMQ CURVE for the ingest socket: encrypted, with capture nodes authenticated by their keys.

The alternative to the shared token (:mod:`.auth`) when the positions of people must not travel in
clear. Key layout (made by :func:`make_keys`, ZeroMQ's certificate files):

* server: ``DIR/server.key_secret`` (its key pair) and ``DIR/clients/*.key`` — the public keys of the
  capture nodes allowed in (copy each node's ``.key`` there);
* capture node: ``DIR/<name>.key_secret`` (its key pair) and the server's public ``server.key``.

A node whose key is not in ``clients/`` is refused during the handshake: none of its frames reach
the server.
"""

from __future__ import annotations

import os
from pathlib import Path
import zmq
import zmq.auth
from zmq.auth.thread import ThreadAuthenticator

from ..errors import InputValueError

CLIENTS_DIR = "clients"
#: Bytes CURVE adds to each message part on the wire (libzmq's MESSAGE command: the name "\x07MESSAGE"
#: 8, the nonce 8, the Poly1305 tag 16, the flags byte 1); ZeroMQ's size limit counts them.
CURVE_MESSAGE_OVERHEAD_BYTES = 8 + 8 + 16 + 1


def make_keys(directory: str | os.PathLike[str], name: str) -> tuple[Path, Path]:
    """Create key pair ``name`` in ``directory``; returns (public ``.key``, secret ``.key_secret``) paths."""
    if not zmq.has("curve"):
        raise InputValueError("this pyzmq / libzmq has no CURVE support (build libzmq with libsodium), use --token instead")
    Path(directory).mkdir(parents=True, exist_ok=True)
    public, secret = zmq.auth.create_certificates(directory, name)
    return Path(public), Path(secret)


def _load(path: Path, secret: bool) -> tuple[bytes, bytes | None]:
    if not path.exists():
        raise InputValueError(f"{path}: no such key file (make keys with skelfuse.net.curve.make_keys)")
    public, secret_key = zmq.auth.load_certificate(path)
    if secret and secret_key is None:
        raise InputValueError(f"{path}: holds no secret key (expected a .key_secret file)")
    return public, secret_key


class CurveServer:
    """CURVE on a server socket with an allow-list; ``close()`` stops the authenticator thread."""

    def __init__(self, context: zmq.Context, key_dir: str | os.PathLike[str]) -> None:
        key_dir = Path(key_dir)
        self.public, self.secret = _load(key_dir / "server.key_secret", secret=True)
        clients = key_dir / CLIENTS_DIR
        if not clients.is_dir() or not any(clients.glob("*.key")):
            raise InputValueError(f"{clients}: no client public keys (*.key): no capture node could connect")
        self._auth = ThreadAuthenticator(context)
        self._auth.start()
        self._auth.configure_curve(domain="*", location=str(clients))

    def apply(self, socket: zmq.Socket) -> None:
        """Make ``socket`` (before bind) a CURVE server."""
        socket.curve_secretkey = self.secret
        socket.curve_publickey = self.public
        socket.curve_server = True

    def close(self) -> None:
        self._auth.stop()


def apply_client(socket: zmq.Socket, key_secret_file: str | os.PathLike[str], server_key_file: str | os.PathLike[str]) -> None:
    """Make ``socket`` (before connect) a CURVE client with its own key pair and the server's public key."""
    public, secret = _load(Path(key_secret_file), secret=True)
    server_public, _ = _load(Path(server_key_file), secret=False)
    socket.curve_secretkey = secret
    socket.curve_publickey = public
    socket.curve_serverkey = server_public

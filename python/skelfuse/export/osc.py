"""Open Sound Control 1.0 encoding: the messages and bundles the VMC protocol sends over UDP.

OSC 1.0 (opensoundcontrol.org/spec-1_0): a *string* is its ASCII bytes, a NUL, and NULs up to a
multiple of 4 bytes; a *message* is the address (string), the type tags (string ``","`` + one letter
per argument) and the arguments, big-endian — ``i`` int32, ``f`` float32, ``s`` string; a *bundle*
is ``"#bundle"`` (string), a 64-bit time tag (1 = immediately) and its elements, each preceded by
its size as int32. A VMC frame is one bundle of ~55 messages of the same shape (address, name,
seven floats), so :class:`TransformMessages` builds their fixed prefix once and packs the floats with
one precompiled struct: ~1 µs per message instead of the tens a general-purpose builder takes.
The tests read every byte back with python-osc, an independent implementation.
"""

from __future__ import annotations

import socket
import struct
from collections.abc import Iterable

from ..errors import InputValueError

#: The time tag "immediately" (OSC 1.0: 63 zero bits and a 1).
IMMEDIATELY = 1
_BUNDLE_HEAD = b"#bundle\0"
_SIZE = struct.Struct(">i")
_TIME_TAG = struct.Struct(">Q")
_ARGUMENT = {"i": struct.Struct(">i"), "f": struct.Struct(">f")}


def osc_string(text: str) -> bytes:
    """``text`` as an OSC string (ASCII, NUL-terminated, padded to 4 bytes)."""
    try:
        raw = text.encode("ascii")
    except UnicodeEncodeError:
        raise InputValueError(f"OSC string: expected ASCII text, got {text!r}") from None
    if b"\0" in raw:
        raise InputValueError(f"OSC string: expected no NUL character, got {text!r}")
    return raw + b"\0" * (4 - len(raw) % 4)


def message(address: str, type_tags: str, *arguments: object) -> bytes:
    """One OSC message: ``type_tags`` one of ``i f s`` per argument (``message("/VMC/Ext/OK", "i", 1)``)."""
    if not address.startswith("/"):
        raise InputValueError(f"OSC address: expected a path starting with '/', got {address!r}")
    if len(type_tags) != len(arguments):
        raise InputValueError(f"OSC message {address}: {len(type_tags)} type tags {type_tags!r} for {len(arguments)} arguments")
    parts = [osc_string(address), osc_string("," + type_tags)]
    for tag, value in zip(type_tags, arguments):
        if tag == "s":
            parts.append(osc_string(str(value)))
        elif tag in _ARGUMENT:
            parts.append(_ARGUMENT[tag].pack(int(value) if tag == "i" else float(value)))  # type: ignore[call-overload]
        else:
            raise InputValueError(f"OSC message {address}: type tag {tag!r} not supported (expected i, f or s)")
    return b"".join(parts)


class TransformMessages:
    """Messages ``address s f f f f f f f`` (a name, a position and a quaternion), as bundle
    elements (size prefix included), with the constant bytes built once per name."""

    _FLOATS = struct.Struct(">7f")

    def __init__(self, address: str) -> None:
        self._head = osc_string(address) + osc_string(",sfffffff")
        self._by_name: dict[str, bytes] = {}

    def element(self, name: str, x: float, y: float, z: float, qx: float, qy: float, qz: float, qw: float) -> bytes:
        """The size-prefixed bundle element of one message."""
        head = self._by_name.get(name)
        if head is None:
            body = self._head + osc_string(name)
            head = self._by_name[name] = _SIZE.pack(len(body) + self._FLOATS.size) + body
        return head + self._FLOATS.pack(x, y, z, qx, qy, qz, qw)


def element(encoded: bytes) -> bytes:
    """An encoded message (or bundle) as a bundle element: its size as int32, then its bytes."""
    return _SIZE.pack(len(encoded)) + encoded


def bundle(elements: Iterable[bytes], time_tag: int = IMMEDIATELY) -> bytes:
    """One OSC bundle of bundle elements (from :func:`element` or :meth:`TransformMessages.element`)."""
    return b"".join([_BUNDLE_HEAD, _TIME_TAG.pack(time_tag), *elements])


class UdpSender:
    """Datagrams to ``host:port`` (resolved once, IPv4 or IPv6). Unconnected, so a receiver that is not
    listening yet (or any more) costs nothing: the datagram is dropped, as OSC over UDP expects."""

    def __init__(self, host: str, port: int) -> None:
        try:
            family, kind, proto, _, address = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM)[0]
        except socket.gaierror as e:
            raise InputValueError(f"OSC receiver: cannot resolve {host!r}: {e}") from None
        self.address = address
        self.socket = socket.socket(family, kind, proto)

    def send(self, datagram: bytes) -> None:
        self.socket.sendto(datagram, self.address)

    def close(self) -> None:
        self.socket.close()

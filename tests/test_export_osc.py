"""skelfuse's OSC 1.0 encoder, read back by python-osc (an independent implementation)."""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st
from skelfuse.errors import InputValueError
from skelfuse.export import osc

pythonosc = pytest.importorskip("pythonosc")
from pythonosc.osc_bundle import OscBundle  # noqa: E402 - after the importorskip
from pythonosc.osc_message import OscMessage  # noqa: E402

ascii_text = st.text(alphabet=st.characters(min_codepoint=1, max_codepoint=127), max_size=40)
address = ascii_text.map(lambda s: "/" + s.replace("#", "").replace(" ", ""))
f32 = st.floats(width=32, allow_nan=False)
i32 = st.integers(-(2**31), 2**31 - 1)
argument = st.one_of(st.tuples(st.just("i"), i32), st.tuples(st.just("f"), f32), st.tuples(st.just("s"), ascii_text))


@given(address, st.lists(argument, max_size=8))
def test_messages_read_back_with_python_osc(addr, arguments):
    tags = "".join(tag for tag, _ in arguments)
    data = osc.message(addr, tags, *(value for _, value in arguments))
    assert len(data) % 4 == 0
    decoded = OscMessage(data)
    assert decoded.address == addr
    assert list(decoded.params) == [value for _, value in arguments]


@given(st.lists(st.tuples(ascii_text.filter(bool), st.lists(f32, min_size=7, max_size=7)), min_size=1, max_size=60))
def test_a_bundle_of_transforms_reads_back(transforms):
    bones = osc.TransformMessages("/VMC/Ext/Bone/Pos")
    elements = [bones.element(name, *values) for name, values in transforms]
    elements.append(osc.element(osc.message("/VMC/Ext/OK", "i", 1)))
    decoded = OscBundle(osc.bundle(elements))
    assert decoded.dgram.startswith(b"#bundle\0") and struct.unpack(">Q", decoded.dgram[8:16])[0] == osc.IMMEDIATELY
    contents = list(decoded)
    assert len(contents) == len(transforms) + 1
    for message, (name, values) in zip(contents, transforms):
        assert message.address == "/VMC/Ext/Bone/Pos"
        assert message.params[0] == name
        assert message.params[1:] == [struct.unpack(">f", struct.pack(">f", v))[0] for v in values]
    assert contents[-1].address == "/VMC/Ext/OK" and contents[-1].params == [1]


def test_strings_are_padded_to_four_bytes_with_at_least_one_nul():
    assert osc.osc_string("") == b"\0\0\0\0"
    assert osc.osc_string("abc") == b"abc\0"
    assert osc.osc_string("abcd") == b"abcd\0\0\0\0"


def test_nan_floats_are_sent_as_nan():
    (value,) = OscMessage(osc.message("/x", "f", float("nan"))).params
    assert math.isnan(value)


@pytest.mark.parametrize(
    ("call", "expected"),
    [
        (lambda: osc.osc_string("Hüfte"), "expected ASCII text"),
        (lambda: osc.osc_string("a\0b"), "expected no NUL"),
        (lambda: osc.message("VMC/Ext/OK", "i", 1), "starting with '/'"),
        (lambda: osc.message("/x", "ii", 1), "2 type tags 'ii' for 1 arguments"),
        (lambda: osc.message("/x", "d", 1.0), "type tag 'd' not supported"),
    ],
)
def test_bad_input_is_refused_with_what_was_expected(call, expected):
    with pytest.raises(InputValueError, match=expected):
        call()


def test_an_unknown_receiver_host_is_refused(monkeypatch):
    import socket

    def no_such_host(*args, **kwargs):
        raise socket.gaierror(socket.EAI_NONAME, "Name or service not known")

    monkeypatch.setattr(socket, "getaddrinfo", no_such_host)  # no resolver query from a test
    with pytest.raises(InputValueError, match="cannot resolve 'avatar-pc'"):
        osc.UdpSender("avatar-pc", 39539)

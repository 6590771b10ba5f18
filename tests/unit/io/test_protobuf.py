"""The protobuf wire-format reader, on descriptors and messages encoded by the test."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from unit.io import logmaker as lm

from selftof.io.decode import decode_camera
from selftof.io.errors import DecodeError
from selftof.io.protobuf import message_decoder
from selftof.io.reader import open_log


def test_foxglove_raw_image_decodes_from_its_descriptor() -> None:
    rgb = lm.camera_image(2, 8, 6)
    decode = message_decoder(lm.foxglove_raw_image_descriptor(), "foxglove.RawImage")
    msg = decode(lm.foxglove_raw_image(1_500_000_007, rgb))
    assert (msg.width, msg.height, msg.encoding, msg.frame_id) == (8, 6, "rgb8", "cam")
    assert (msg.timestamp.seconds, msg.timestamp.nanos) == (1, 500_000_007)
    np.testing.assert_array_equal(np.frombuffer(msg.data, np.uint8).reshape(6, 8, 3), rgb)


def test_packed_repeated_signed_and_defaults() -> None:
    # message M { repeated double k = 1; sint32 z = 2; int64 n = 3; string s = 4; }
    m = (
        lm.pb(1, "M")
        + lm.pb(2, lm.pb_field("k", 1, 1, repeated=True))
        + lm.pb(2, lm.pb_field("z", 2, 17))
        + lm.pb(2, lm.pb_field("n", 3, 3))
        + lm.pb(2, lm.pb_field("s", 4, 9))
    )
    descriptor = lm.pb(1, lm.pb(2, "t") + lm.pb(4, m))
    decode = message_decoder(descriptor, "t.M")
    packed = np.array([1.5, -2.0, 3.25], "<f8").tobytes()
    raw = lm.pb(1, packed) + lm.pb(2, 5, 0) + lm.pb(3, (1 << 64) - 7, 0)
    msg = decode(raw)
    assert msg.k == [1.5, -2.0, 3.25]
    assert msg.z == -3  # zigzag 5 -> -3
    assert msg.n == -7
    assert msg.s == ""


def test_bad_input_is_a_decode_error() -> None:
    with pytest.raises(DecodeError, match="does not define"):
        message_decoder(lm.foxglove_raw_image_descriptor(), "foxglove.Nothing")
    decode = message_decoder(lm.foxglove_raw_image_descriptor(), "foxglove.RawImage")
    with pytest.raises(DecodeError):
        decode(b"\x32\xff\x01")  # field 6, length 255, no payload


def test_protobuf_mcap_camera_reads_through_the_log_reader(tmp_path: Path) -> None:
    path = lm.write_foxglove_protobuf(tmp_path / "pb.mcap", lm.LogSpec(frames=4))
    with open_log(path) as reader:
        message = reader.first("/cam/image")
        assert message is not None
        frame = decode_camera(message)
    np.testing.assert_array_equal(frame.image_rgb, lm.camera_image(0))
    assert frame.stamp_ns == lm.T0_NS

"""Decode protobuf messages (Foxglove's schemas in MCAP) from the schema's FileDescriptorSet.

An MCAP channel with `protobuf` encoding carries its schema as a serialised
`google.protobuf.FileDescriptorSet`. The `protobuf` package is not a dependency of selftof, so this
module reads the wire format itself (https://protobuf.dev/programming-guides/encoding/): first the
descriptor set, for the field names, numbers and types of every message, then each message with
them. It covers what sensor messages use: scalars, strings, bytes, nested messages, repeated
fields packed or not. Groups (deprecated) and maps of non-scalar keys are not supported.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Any

from selftof.io.errors import DecodeError

__all__ = ["message_decoder"]

# Wire types.
_VARINT, _I64, _LEN, _I32 = 0, 1, 2, 5
# FieldDescriptorProto.Type values (descriptor.proto).
_DOUBLE, _FLOAT, _INT64, _UINT64, _INT32, _FIXED64, _FIXED32, _BOOL = 1, 2, 3, 4, 5, 6, 7, 8
_STRING, _GROUP, _MESSAGE, _BYTES, _UINT32, _ENUM = 9, 10, 11, 12, 13, 14
_SFIXED32, _SFIXED64, _SINT32, _SINT64 = 15, 16, 17, 18
_REPEATED = 3
_FIXED_FORMATS = {
    _DOUBLE: "<d",
    _FLOAT: "<f",
    _FIXED64: "<Q",
    _FIXED32: "<I",
    _SFIXED64: "<q",
    _SFIXED32: "<i",
}
_DEFAULTS: dict[int, Any] = {_STRING: "", _BYTES: b"", _BOOL: False, _DOUBLE: 0.0, _FLOAT: 0.0}


@dataclass(frozen=True)
class _Field:
    name: str
    number: int
    repeated: bool
    type: int
    type_name: str


@dataclass
class _MessageType:
    full_name: str
    fields: dict[int, _Field] = field(default_factory=dict)


def _varint(buf: memoryview, pos: int) -> tuple[int, int]:
    """Return (value, next position) of the varint at `pos`."""
    value = 0
    shift = 0
    while True:
        if pos >= len(buf):
            raise DecodeError("protobuf: truncated varint")
        byte = buf[pos]
        pos += 1
        value |= (byte & 0x7F) << shift
        if not byte & 0x80:
            return value, pos
        shift += 7
        if shift > 63:
            raise DecodeError("protobuf: varint longer than 10 bytes")


def _fields(buf: memoryview) -> Iterator[tuple[int, int, Any]]:
    """Yield (field number, wire type, value) of a serialised message.

    The value is an int for varints, a memoryview of the payload for the other wire types.
    """
    pos = 0
    end = len(buf)
    while pos < end:
        key, pos = _varint(buf, pos)
        number, wire = key >> 3, key & 7
        if wire == _VARINT:
            value, pos = _varint(buf, pos)
            yield number, wire, value
            continue
        if wire == _LEN:
            size, pos = _varint(buf, pos)
        elif wire == _I64:
            size = 8
        elif wire == _I32:
            size = 4
        else:
            raise DecodeError(f"protobuf: unsupported wire type {wire} (field {number})")
        if pos + size > end:
            raise DecodeError(f"protobuf: field {number} runs past the end of the message")
        yield number, wire, buf[pos : pos + size]
        pos += size


def _text(value: Any) -> str:
    return bytes(value).decode("utf-8")


def _parse_message_type(buf: memoryview, scope: str, out: dict[str, _MessageType]) -> None:
    """Add a DescriptorProto (and its nested types) to `out`, named from `scope`."""
    name = ""
    fields: list[_Field] = []
    nested: list[memoryview] = []
    for number, _, value in _fields(buf):
        if number == 1:
            name = _text(value)
        elif number == 2:
            fname, fnum, label, ftype, tname = "", 0, 1, 0, ""
            for n, _, v in _fields(value):
                if n == 1:
                    fname = _text(v)
                elif n == 3:
                    fnum = v
                elif n == 4:
                    label = v
                elif n == 5:
                    ftype = v
                elif n == 6:
                    tname = _text(v)
            fields.append(_Field(fname, fnum, label == _REPEATED, ftype, tname))
        elif number == 3:
            nested.append(value)
    full = f"{scope}.{name}"
    out[full] = _MessageType(full, {f.number: f for f in fields})
    for inner in nested:
        _parse_message_type(inner, full, out)


def _parse_descriptor_set(data: bytes) -> dict[str, _MessageType]:
    """Return every message type of a FileDescriptorSet by its full name (`.pkg.Name`)."""
    out: dict[str, _MessageType] = {}
    for number, _, file in _fields(memoryview(data)):
        if number != 1:
            continue
        package = ""
        messages: list[memoryview] = []
        for n, _, v in _fields(file):
            if n == 2:
                package = _text(v)
            elif n == 4:
                messages.append(v)
        scope = f".{package}" if package else ""
        for message in messages:
            _parse_message_type(message, scope, out)
    return out


def _scalar(ftype: int, wire: int, value: Any) -> Any:
    """Return one scalar field value of type `ftype` from its wire form."""
    if wire == _VARINT:
        if ftype in (_SINT32, _SINT64):
            return (value >> 1) ^ -(value & 1)
        if ftype == _BOOL:
            return bool(value)
        if ftype in (_INT32, _INT64, _ENUM) and value >= 1 << 63:
            return value - (1 << 64)
        if ftype == _INT32 and value >= 1 << 31:
            return value - (1 << 32)
        return value
    fmt = _FIXED_FORMATS.get(ftype)
    if fmt is not None:
        return struct.unpack(fmt, value)[0]
    if ftype == _STRING:
        return _text(value)
    if ftype == _BYTES:
        return bytes(value)
    raise DecodeError(f"protobuf: field type {ftype} cannot come as wire type {wire}")


def _packed(ftype: int, buf: memoryview) -> list[Any]:
    """Return the values of a packed repeated scalar field."""
    fmt = _FIXED_FORMATS.get(ftype)
    if fmt is not None:
        return list(struct.unpack(f"<{len(buf) // struct.calcsize(fmt)}{fmt[1]}", buf))
    values = []
    pos = 0
    while pos < len(buf):
        raw, pos = _varint(buf, pos)
        values.append(_scalar(ftype, _VARINT, raw))
    return values


def _decode(buf: memoryview, mtype: _MessageType, types: dict[str, _MessageType]) -> Any:
    """Return a namespace of one message; absent fields get proto3 defaults."""
    values: dict[str, Any] = {}
    for f in mtype.fields.values():
        if f.repeated:
            values[f.name] = []
        elif f.type == _MESSAGE:
            values[f.name] = None
        else:
            values[f.name] = _DEFAULTS.get(f.type, 0)
    for number, wire, value in _fields(buf):
        known = mtype.fields.get(number)
        if known is None:
            continue  # unknown fields are skipped, as protobuf does
        f = known
        if f.type == _MESSAGE:
            inner = types.get(f.type_name)
            if inner is None:
                raise DecodeError(f"protobuf: type {f.type_name} is not in the schema")
            item = _decode(value, inner, types)
        elif f.type == _GROUP:
            raise DecodeError("protobuf: groups are not supported")
        elif f.repeated and wire == _LEN and f.type not in (_STRING, _BYTES):
            values[f.name].extend(_packed(f.type, value))
            continue
        else:
            item = _scalar(f.type, wire, value)
        if f.repeated:
            values[f.name].append(item)
        else:
            values[f.name] = item
    return SimpleNamespace(**values)


def message_decoder(descriptor_set: bytes, type_name: str) -> Callable[[bytes], Any]:
    """Return a decoder of `type_name` messages from a serialised FileDescriptorSet."""
    types = _parse_descriptor_set(descriptor_set)
    mtype = types.get("." + type_name.lstrip("."))
    if mtype is None:
        raise DecodeError(f"protobuf: the schema does not define {type_name}")

    def decode(raw: bytes) -> Any:
        return _decode(memoryview(raw), mtype, types)

    return decode

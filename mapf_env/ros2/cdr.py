"""A fast CDR codec for the ``mapf_interfaces`` messages (plain XCDR1, as ROS 2 puts them on the
wire and in rosbag2 files).

Why not ``IdlStruct.serialize``: cyclonedds's pure-Python codec takes about 50 ms for one
``MAPFInstance`` of the thesis's warehouse (4444 blocked cells) and as long again for a
``MAPFSolution`` of 100 paths; the issue's budget for the whole round trip outside the planner is
5 ms. Here a ``Position[]`` sequence is one ``numpy.frombuffer`` (each ``Position`` is three
8-byte fields, so the elements lie back to back), and everything else is ``struct``.

Rules (OMG DDS-XTypes 1.3, 7.4.3, XCDR version 1, as rmw_cyclonedds and rmw_fastrtps write):

* a 4-byte encapsulation header ``00 01 00 00`` (CDR little endian; ``00 00`` big endian is
  read too), then the members in declaration order;
* each primitive aligned to its size (``int64``/``float64`` to 8) from the first byte after the
  header; ``bool`` one byte; a ``string`` is a ``uint32`` length counting the terminating NUL,
  the bytes and the NUL; a sequence is a ``uint32`` element count then the elements.

Decoded messages are the :mod:`mapf_env.ros2.messages` classes, except that every
``Position[]`` field holds a numpy record array of :data:`POSITION_DTYPE` (fields ``pos_x``,
``pos_y``, ``theta``); :func:`encode` takes either that or a list of ``Position``. A payload that
is truncated, too long, or declares more elements than it holds raises
:class:`~mapf_env.errors.MessageError`; nothing is allocated from an unchecked length.
Tests check both directions against cyclonedds and rosbags byte for byte.
"""

from __future__ import annotations

import struct
from typing import Any

import numpy as np

from mapf_env.errors import MessageError
from mapf_env.ros2 import messages as m

POSITION_DTYPE = np.dtype([("pos_x", "<i8"), ("pos_y", "<i8"), ("theta", "<f8")])
HEADER_LE = b"\x00\x01\x00\x00"
HEADER_BE = b"\x00\x00\x00\x00"

# field kinds: primitive codes of ``struct``, "str", a message class, or ("seq", class)
_PRIM = {"q": 8, "d": 8, "h": 2, "?": 1, "I": 4}
_SCHEMA: dict[type, list[tuple[str, Any]]] = {
    m.Position: [("pos_x", "q"), ("pos_y", "q"), ("theta", "d")],
    m.MapInfo: [("id", "q"), ("step", "q"), ("number_robots", "q"), ("size_x", "q"),
                ("size_y", "q"), ("blocked", ("seq", m.Position))],
    m.CheckpointInfo: [("visited", "?"), ("position", m.Position)],
    m.RobotInfo: [("id", "q"), ("step", "q"), ("robot_id", "q"), ("bucket", "q"),
                  ("optimal_length", "d"), ("position", m.Position),
                  ("checkpoints", ("seq", m.CheckpointInfo))],
    m.PathInfo: [("step", "q"), ("robot_id", "q"), ("path", ("seq", m.Position))],
    m.RobotAction: [("id", "q"), ("step", "q"), ("robot_id", "q"), ("move_x", "h"),
                    ("move_y", "h"), ("rotate", "d"), ("path", m.PathInfo)],
    m.StatisticInfo: [("step", "q"), ("highlevel_generated_nodes", "q"),
                      ("highlevel_expanded_nodes", "q"), ("lowlevel_generated_nodes", "q"),
                      ("lowlevel_expanded_nodes", "q"), ("name_algorithm", "str"),
                      ("sum_of_cost", "d"), ("runtime", "d")],
    m.MAPFInstance: [("id", "q"), ("step", "q"), ("map", m.MapInfo),
                     ("robots", ("seq", m.RobotInfo))],
    m.MAPFSolution: [("id", "q"), ("step", "q"), ("name_algorithm", "str"),
                     ("paths", ("seq", m.PathInfo)), ("statistics", m.StatisticInfo)],
}


def _flat(cls: Any) -> bool:
    """A message of only 8-byte primitives (``Position``): its fields lie back to back."""
    return isinstance(cls, type) and all(kind in ("q", "d") for _, kind in _SCHEMA[cls])


def _compile(cls: type) -> list[tuple[Any, ...]]:
    """The schema of ``cls`` as operations. Runs of 8-byte fields (and nested all-8-byte
    messages) become one ``struct`` call after one alignment to 8: no padding can occur inside
    such a run, so this is the same encoding, with one Python call instead of one per field."""
    ops: list[tuple[Any, ...]] = []
    run: list[tuple[str, Any]] = []
    codes = ""

    def flush() -> None:
        nonlocal run, codes
        if run:
            ops.append(("run", struct.Struct("<" + codes), struct.Struct(">" + codes), run))
            run, codes = [], ""

    for name, kind in _SCHEMA[cls]:
        if kind in ("q", "d"):
            run.append((name, None))
            codes += kind
        elif _flat(kind):
            run.append((name, kind))
            codes += "".join(k for _, k in _SCHEMA[kind])
        else:
            flush()
            if isinstance(kind, tuple):
                ops.append(("seq", name, kind[1]))
            elif isinstance(kind, str):
                ops.append(("str" if kind == "str" else "prim", name, kind))
            else:
                ops.append(("msg", name, kind))
    flush()
    return ops


_OPS = {cls: _compile(cls) for cls in _SCHEMA}
_FIELDS = {cls: [name for name, _ in _SCHEMA[cls]] for cls in _SCHEMA}


def positions_array(values: Any) -> np.ndarray:
    """A :data:`POSITION_DTYPE` array from a record array, a list of ``Position`` or an
    ``(n, 2)`` / ``(n, 3)`` array of ``(pos_x, pos_y[, theta])``."""
    if isinstance(values, np.ndarray) and values.dtype.names is not None:
        return values.astype(POSITION_DTYPE, copy=False)
    if isinstance(values, np.ndarray):
        out = np.zeros(values.shape[0], dtype=POSITION_DTYPE)
        out["pos_x"], out["pos_y"] = values[:, 0], values[:, 1]
        if values.shape[1] > 2:
            out["theta"] = values[:, 2]
        return out
    out = np.zeros(len(values), dtype=POSITION_DTYPE)
    for i, p in enumerate(values):
        out[i] = (p.pos_x, p.pos_y, p.theta)
    return out


# ---------------------------------------------------------------------------------------------
# encoding
# ---------------------------------------------------------------------------------------------
class _Writer:
    __slots__ = ("buf",)

    def __init__(self) -> None:
        self.buf = bytearray(HEADER_LE)

    def align(self, size: int) -> None:
        pad = (-(len(self.buf) - 4)) % size
        if pad:
            self.buf += b"\x00" * pad

    def prim(self, code: str, value: Any) -> None:
        self.align(_PRIM[code])
        self.buf += struct.pack("<" + code, value)

    def string(self, value: str) -> None:
        raw = value.encode("utf-8") + b"\x00"
        self.prim("I", len(raw))
        self.buf += raw

    def message(self, cls: type, msg: Any) -> None:
        for op in _OPS[cls]:
            kind = op[0]
            if kind == "run":
                values: list[Any] = []
                for name, sub in op[3]:
                    value = getattr(msg, name)
                    if sub is None:
                        values.append(value)
                    else:
                        values.extend(getattr(value, f) for f in _FIELDS[sub])
                self.align(8)
                self.buf += op[1].pack(*values)
            elif kind == "seq":
                self.sequence(op[2], getattr(msg, op[1]))
            elif kind == "str":
                self.string(getattr(msg, op[1]))
            elif kind == "prim":
                self.prim(op[2], getattr(msg, op[1]))
            else:
                self.message(op[2], getattr(msg, op[1]))

    def sequence(self, cls: type, values: Any) -> None:
        if cls is m.Position:
            arr = positions_array(values)
            self.prim("I", arr.shape[0])
            if arr.shape[0]:
                self.align(8)
                self.buf += arr.tobytes()
            return
        self.prim("I", len(values))
        for value in values:
            self.message(cls, value)


def encode(msg: Any) -> bytes:
    """The CDR payload (with its encapsulation header) of a message."""
    cls = type(msg)
    if cls not in _SCHEMA:
        raise MessageError(f"expected a mapf_interfaces message, found {cls.__name__}")
    w = _Writer()
    w.message(cls, msg)
    return bytes(w.buf)


# ---------------------------------------------------------------------------------------------
# decoding
# ---------------------------------------------------------------------------------------------
class _Reader:
    __slots__ = ("data", "pos", "order", "dtype")

    def __init__(self, data: bytes, order: str) -> None:
        self.data = memoryview(data)
        self.pos = 4
        self.order = order
        self.dtype = POSITION_DTYPE if order == "<" else POSITION_DTYPE.newbyteorder(">")

    def need(self, size: int, what: str) -> None:
        if self.pos + size > len(self.data):
            raise MessageError(f"expected {size} more byte(s) for {what} at offset {self.pos}, "
                               f"found a payload of {len(self.data)} bytes (truncated)")

    def align(self, size: int) -> None:
        self.pos += (-(self.pos - 4)) % size

    def prim(self, code: str, what: str) -> Any:
        size = _PRIM[code]
        self.align(size)
        self.need(size, what)
        value = struct.unpack_from(self.order + code, self.data, self.pos)[0]
        self.pos += size
        return value

    def string(self, what: str) -> str:
        n = self.prim("I", what)
        self.need(n, what)
        raw = bytes(self.data[self.pos:self.pos + n])
        self.pos += n
        if n == 0 or raw[-1] != 0:
            raise MessageError(f"expected a NUL-terminated string for {what}, found {raw[:32]!r}")
        try:
            return raw[:-1].decode("utf-8")
        except UnicodeDecodeError as exc:
            raise MessageError(f"expected UTF-8 text for {what}, found {raw[:32]!r}") from exc

    def message(self, cls: type, what: str) -> Any:
        values = {}
        for op in _OPS[cls]:
            kind = op[0]
            if kind == "run":
                packer = op[1] if self.order == "<" else op[2]
                self.align(8)
                self.need(packer.size, what)
                flat = packer.unpack_from(self.data, self.pos)
                self.pos += packer.size
                k = 0
                for name, sub in op[3]:
                    if sub is None:
                        values[name] = flat[k]
                        k += 1
                    else:
                        n = len(_FIELDS[sub])
                        values[name] = sub(*flat[k:k + n])
                        k += n
            elif kind == "seq":
                values[op[1]] = self.sequence(op[2], f"{what}.{op[1]}")
            elif kind == "str":
                values[op[1]] = self.string(f"{what}.{op[1]}")
            elif kind == "prim":
                values[op[1]] = self.prim(op[2], f"{what}.{op[1]}")
            else:
                values[op[1]] = self.message(op[2], f"{what}.{op[1]}")
        return cls(**values)

    def sequence(self, cls: type, what: str) -> Any:
        n = self.prim("I", what)
        if cls is m.Position:
            if n == 0:
                return np.zeros(0, dtype=POSITION_DTYPE)
            self.align(8)
            self.need(24 * n, what)
            arr = np.frombuffer(self.data, dtype=self.dtype, count=n, offset=self.pos)
            self.pos += 24 * n
            return arr.astype(POSITION_DTYPE)   # a copy that owns its memory, native order
        smallest = 1 if cls is m.CheckpointInfo else 8
        self.need(n * smallest, what)   # no element is smaller: a bad count fails here
        return [self.message(cls, what) for _ in range(n)]


def decode(cls: type, data: bytes) -> Any:
    """A message of type ``cls`` from its CDR payload (module docstring)."""
    if cls not in _SCHEMA:
        raise MessageError(f"expected a mapf_interfaces message class, found {cls!r}")
    data = bytes(data)
    if len(data) < 4 or data[:2] not in (HEADER_LE[:2], HEADER_BE[:2]):
        raise MessageError(f"expected a CDR payload starting with 00 01 (little endian) or "
                           f"00 00, found {data[:4].hex(' ') or 'no bytes'}")
    reader = _Reader(data, "<" if data[1] == 1 else ">")
    try:
        msg = reader.message(cls, cls.__name__)
    except struct.error as exc:   # pragma: no cover - need() checks every read first
        raise MessageError(f"expected a {cls.__name__} payload, found {exc}") from exc
    # CDR pads a payload to a multiple of 4; more than that is not this type
    if len(data) - reader.pos > 3 + (-(reader.pos - 4)) % 4:
        raise MessageError(f"expected a {cls.__name__} payload of {reader.pos} bytes, found "
                           f"{len(data)} (trailing data)")
    return msg

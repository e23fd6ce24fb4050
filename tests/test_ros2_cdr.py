"""The mapf_interfaces messages: our CDR bytes equal cyclonedds's and those of rosbags, an
independent serializer that reads the shipped .msg texts; names follow ROS 2's conventions."""

from __future__ import annotations

import contextlib
import re
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("cyclonedds")
pytest.importorskip("rosbags")
pytestmark = pytest.mark.ros2

from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from rosbags.typesys import Stores, get_types_from_msg, get_typestore  # noqa: E402

from mapf_env.errors import MessageError  # noqa: E402
from mapf_env.ros2 import cdr, interfaces  # noqa: E402
from mapf_env.ros2 import messages as m  # noqa: E402


@pytest.fixture(scope="module")
def typestore():
    store = get_typestore(Stores.EMPTY)
    for name in interfaces.MESSAGE_NAMES:
        store.register(get_types_from_msg(interfaces.msg_text(name),
                                          interfaces.ros_type_name(name)))
    return store


def to_rosbags(store, msg):
    """The rosbags object of one of our messages (Position arrays as lists of Position)."""
    name = type(msg).__name__
    cls = store.types[interfaces.ros_type_name(name)]
    values = []
    for field_name, kind in cdr._SCHEMA[type(msg)]:
        value = getattr(msg, field_name)
        if isinstance(kind, tuple):
            if kind[1] is m.Position:
                value = [m.Position(int(p["pos_x"]), int(p["pos_y"]), float(p["theta"]))
                         for p in cdr.positions_array(value)]
            value = [to_rosbags(store, v) for v in value]
        elif isinstance(kind, type):
            value = to_rosbags(store, value)
        values.append(value)
    return cls(*values)


i64 = st.integers(-(1 << 63), (1 << 63) - 1)
f64 = st.floats(allow_nan=False)
positions = st.builds(m.Position, i64, i64, f64)
text = st.text(max_size=12)
paths = st.builds(m.PathInfo, i64, i64, st.lists(positions, max_size=4))
checkpoints = st.builds(m.CheckpointInfo, st.booleans(), positions)
robots = st.builds(m.RobotInfo, i64, i64, i64, i64, f64, positions,
                   st.lists(checkpoints, max_size=3))
maps = st.builds(m.MapInfo, i64, i64, i64, i64, i64, st.lists(positions, max_size=4))
stats = st.builds(m.StatisticInfo, i64, i64, i64, i64, i64, text, f64, f64)
STRATEGIES = {
    "Position": positions,
    "MapInfo": maps,
    "CheckpointInfo": checkpoints,
    "RobotInfo": robots,
    "PathInfo": paths,
    "RobotAction": st.builds(m.RobotAction, i64, i64, i64, st.integers(-(1 << 15), (1 << 15) - 1),
                             st.integers(-(1 << 15), (1 << 15) - 1), f64, paths),
    "StatisticInfo": stats,
    "MAPFInstance": st.builds(m.MAPFInstance, i64, i64, maps, st.lists(robots, max_size=3)),
    "MAPFSolution": st.builds(m.MAPFSolution, i64, i64, text, st.lists(paths, max_size=3), stats),
}


@pytest.mark.parametrize("name", interfaces.MESSAGE_NAMES)
def test_cdr__every_message_matches_cyclonedds_and_rosbags(name, typestore):
    @settings(max_examples=25, deadline=None)
    @given(STRATEGIES[name])
    def check(msg):
        ours = cdr.encode(msg)
        assert ours == msg.serialize(), name
        theirs = bytes(typestore.serialize_cdr(to_rosbags(typestore, msg),
                                               interfaces.ros_type_name(name)))
        assert ours == theirs, name
        back = cdr.decode(type(msg), theirs)
        assert cdr.encode(back) == ours

    check()


@pytest.mark.parametrize("name", interfaces.MESSAGE_NAMES)
def test_msg_files__fields_in_order_as_the_dds_types(name):
    fields = [line.split()[1] for line in interfaces.msg_text(name).splitlines()
              if line.strip() and not line.startswith("#")]
    assert fields == list(m.MESSAGES[name].__dataclass_fields__)
    assert fields == [f for f, _ in cdr._SCHEMA[m.MESSAGES[name]]]


def test_msg_files__are_the_thesis_definitions():
    thesis = Path(__file__).resolve().parents[1] / ".." / "shared" / "THESIS.md"
    if not thesis.exists():
        pytest.skip("THESIS.md not beside the checkout")
    block = thesis.read_text().split("Message definitions")[1].split("```")[1]
    parts = re.split(r"^# (\w+)\.msg\n", block, flags=re.M)[1:]
    defs = dict(zip(parts[::2], parts[1::2], strict=True))
    assert sorted(defs) == sorted(interfaces.MESSAGE_NAMES)
    for name, body in defs.items():
        assert interfaces.msg_text(name).strip() == body.strip(), name


def test_names__ros2_conventions():
    assert m.MAPFInstance.__idl_typename__ == "mapf_interfaces::msg::dds_::MAPFInstance_"
    assert m.dds_topic_name(m.INSTANCE_INFO) == "rt/mapf_instance_info"
    assert m.dds_topic_name(m.robot_info_topic(7)) == "rt/mapf_robot_info_7"
    pkg = interfaces.package_dir()
    assert (pkg / "package.xml").is_file() and (pkg / "CMakeLists.txt").is_file()
    cmake = (pkg / "CMakeLists.txt").read_text()
    for name in interfaces.MESSAGE_NAMES:
        assert f'"msg/{name}.msg"' in cmake


def test_decode__position_sequences_are_arrays():
    msg = m.PathInfo(3, 4, [m.Position(1, 2, 0.5), m.Position(3, 4, 0.0)])
    back = cdr.decode(m.PathInfo, cdr.encode(msg))
    assert back.path.dtype == cdr.POSITION_DTYPE
    assert back.path["pos_x"].tolist() == [1, 3] and back.path["pos_y"].tolist() == [2, 4]


def test_decode__big_endian_payload():
    msg = m.PathInfo(3, 4, [m.Position(1, 2, 0.5)])
    from cyclonedds.idl._support import Endianness

    big = msg.serialize(endianness=Endianness.Big)
    assert big[:2] == b"\x00\x00"
    assert cdr.encode(cdr.decode(m.PathInfo, big)) == cdr.encode(msg)


@pytest.mark.parametrize("payload", [
    b"", b"\x00\x01", b"\x07\x07\x00\x00" + bytes(40),
    cdr.encode(m.MAPFSolution(1, 2, "pbs", [m.PathInfo(0, 0, [m.Position()])]))[:-5],
    b"\x00\x01\x00\x00" + b"\xff" * 64,                      # huge lengths
    cdr.encode(m.StatisticInfo()) + bytes(16),               # trailing data
])
def test_decode__bad_payloads_raise_message_error(payload):
    with pytest.raises(MessageError):
        cdr.decode(m.MAPFSolution if len(payload) < 100 else m.StatisticInfo, payload)


def test_decode__garbage_never_raises_anything_else():
    rng = np.random.default_rng(0)
    good = cdr.encode(m.MAPFInstance(1, 2, m.MapInfo(blocked=[m.Position(1, 1)]),
                                     [m.RobotInfo(checkpoints=[m.CheckpointInfo()])]))
    for _ in range(300):
        data = bytearray(good)
        for k in rng.integers(4, len(data), size=3):
            data[k] = int(rng.integers(0, 256))
        cut = int(rng.integers(0, len(data) + 1))
        with contextlib.suppress(MessageError):
            cdr.decode(m.MAPFInstance, bytes(data[:cut]))

"""DDS plumbing for the ROS 2 nodes: one Cyclone DDS participant, ROS 2 names and QoS, raw CDR.

Discovery is local by default: the Cyclone configuration of :func:`cyclone_config` uses only the
loopback interface (address 127.0.0.1, multicast forced on it, and unicast discovery of the
participants on this host: ``Peers`` 127.0.0.1, ``ParticipantIndex`` auto) like ROS 2's
localhost-only mode; nothing is sent through any other interface and only 127.0.0.1 is advertised.
``interface="eth0"`` (``--interface``) opens one network interface instead, with Cyclone's default
multicast discovery. Cyclone binds its receive sockets to the wildcard address whatever the
configuration (upstream cyclonedds issue 2090); a firewall that drops DDS ports (7400 and up,
UDP) on other interfaces closes that gap, see docs/ros2.md.

Topics carry ROS 2's names (``/mapf_instance_info`` is the DDS topic ``rt/mapf_instance_info``)
and the types of :mod:`mapf_env.ros2.messages`; every reader and writer has ROS 2's default QoS
(reliable, volatile, keep last 10). Samples are written and read as raw CDR through
:mod:`mapf_env.ros2.cdr` (fast), so a payload that does not decode is one logged
:class:`~mapf_env.errors.MessageError`, never a dead node.
"""

from __future__ import annotations

import contextlib
import logging
import signal
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

from cyclonedds import core, domain, pub, sub, topic
from cyclonedds._clayer import ddspy_take, ddspy_write  # raw CDR in and out (module docstring)
from cyclonedds.core import Policy, Qos
from cyclonedds.util import duration

from mapf_env.errors import MessageError
from mapf_env.ros2 import cdr
from mapf_env.ros2.messages import dds_topic_name

log = logging.getLogger("mapf_env.ros2")

#: ROS 2's default QoS profile (rmw_qos_profile_default)
ROS2_DEFAULT_QOS = Qos(Policy.Reliability.Reliable(duration(milliseconds=100)),
                       Policy.Durability.Volatile, Policy.History.KeepLast(10))
MAX_PARTICIPANTS = 64   # per host and domain in local mode (MaxAutoParticipantIndex)


def cyclone_config(interface: str | None = None) -> str:
    """The Cyclone DDS XML configuration (module docstring). ``interface``: None for loopback
    only, else the name (``eth0``) or address of the one network interface to use."""
    if interface is None:
        return ("<CycloneDDS><Domain id=\"any\"><General><Interfaces>"
                "<NetworkInterface address=\"127.0.0.1\" multicast=\"true\"/>"
                "</Interfaces></General><Discovery><ParticipantIndex>auto</ParticipantIndex>"
                f"<MaxAutoParticipantIndex>{MAX_PARTICIPANTS}</MaxAutoParticipantIndex>"
                "<Peers><Peer address=\"127.0.0.1\"/></Peers></Discovery></Domain></CycloneDDS>")
    attr = "address" if interface[:1].isdigit() else "name"
    return ("<CycloneDDS><Domain id=\"any\"><General><Interfaces>"
            f"<NetworkInterface {attr}=\"{_xml_escape(interface)}\"/>"
            "</Interfaces></General></Domain></CycloneDDS>")


def _xml_escape(text: str) -> str:
    return (text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
            .replace("\"", "&quot;"))


class Publisher:
    """A DDS writer of one ROS 2 topic; :meth:`publish` writes our CDR encoding."""

    def __init__(self, writer: pub.DataWriter, ros_topic: str) -> None:
        self._writer = writer
        self.topic = ros_topic

    def publish(self, msg: Any) -> None:
        self.publish_raw(cdr.encode(msg))

    def publish_raw(self, payload: bytes) -> None:
        ret = ddspy_write(self._writer._ref, payload)
        if ret < 0:
            raise MessageError(f"DDS write on {self.topic} failed with code {ret}")

    @property
    def matched(self) -> int:
        """Readers currently matched (discovered) by this writer."""
        return len(self._writer.get_matched_subscriptions())


class Subscription:
    """A DDS reader of one ROS 2 topic."""

    def __init__(self, reader: sub.DataReader, ros_topic: str, msg_type: type) -> None:
        self._reader = reader
        self.topic = ros_topic
        self.msg_type = msg_type
        self.condition = core.ReadCondition(reader, core.SampleState.Any | core.ViewState.Any
                                            | core.InstanceState.Any)

    def take_raw(self, n: int = 64) -> list[bytes]:
        ret = ddspy_take(self._reader._ref, core.SampleState.Any | core.ViewState.Any
                         | core.InstanceState.Any, n)
        if isinstance(ret, int):
            raise MessageError(f"DDS take on {self.topic} failed with code {ret}")
        return [bytes(data) for data, info in ret if info.valid_data]

    def take(self, n: int = 64) -> Iterator[Any]:
        """Decoded messages; a payload that does not decode is logged and skipped."""
        for payload in self.take_raw(n):
            try:
                yield cdr.decode(self.msg_type, payload)
            except MessageError as exc:
                log.error("%s: dropped a %d-byte payload: %s", self.topic, len(payload), exc)

    @property
    def matched(self) -> int:
        return len(self._reader.get_matched_publications())


class Node:
    """One DDS participant with the ROS 2 conventions (module docstring).

    Args:
        name: the node's name, for logs.
        domain_id: the DDS domain (``ROS_DOMAIN_ID``), 0..232.
        interface: None for loopback only (default), else a network interface name or address.
    """

    def __init__(self, name: str, *, domain_id: int = 0, interface: str | None = None) -> None:
        if not 0 <= int(domain_id) <= 232:
            raise MessageError(f"expected a domain id in 0..232 (as ROS_DOMAIN_ID), found {domain_id}")
        self.name = name
        self.domain_id = int(domain_id)
        self._domain = domain.Domain(self.domain_id, cyclone_config(interface))
        self.participant = domain.DomainParticipant(self.domain_id)
        self._topics: dict[str, topic.Topic] = {}
        self._subs: list[Subscription] = []
        self._waitset = core.WaitSet(self.participant)
        self.stop = threading.Event()

    def _topic(self, ros_topic: str, msg_type: type) -> topic.Topic:
        tp = self._topics.get(ros_topic)
        if tp is None:
            tp = topic.Topic(self.participant, dds_topic_name(ros_topic), msg_type,
                             qos=ROS2_DEFAULT_QOS)
            self._topics[ros_topic] = tp
        return tp

    def publisher(self, ros_topic: str, msg_type: type) -> Publisher:
        writer = pub.DataWriter(self.participant, self._topic(ros_topic, msg_type),
                                qos=ROS2_DEFAULT_QOS)
        return Publisher(writer, ros_topic)

    def subscription(self, ros_topic: str, msg_type: type) -> Subscription:
        reader = sub.DataReader(self.participant, self._topic(ros_topic, msg_type),
                                qos=ROS2_DEFAULT_QOS)
        s = Subscription(reader, ros_topic, msg_type)
        self._waitset.attach(s.condition)
        self._subs.append(s)
        return s

    def wait(self, timeout_s: float) -> bool:
        """Block until a subscription has data or ``timeout_s`` passed (short waits keep the
        signal handlers responsive); True when data may be there."""
        return self._waitset.wait(duration(seconds=max(float(timeout_s), 0.0))) > 0

    def close(self) -> None:
        for s in self._subs:
            with contextlib.suppress(Exception):   # best effort at exit
                self._waitset.detach(s.condition)
        self._subs.clear()
        self.participant = None   # type: ignore[assignment]  # the C entities go with it
        self._domain = None   # type: ignore[assignment]


@contextmanager
def stop_on_signals(stop: threading.Event) -> Iterator[None]:
    """Set ``stop`` on SIGINT and SIGTERM inside the block (main thread only), then restore the
    previous handlers: a node finishes its current message and closes its participant."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous: dict[Any, Any] = {}

    def handler(signum: int, _frame: Any) -> None:
        log.info("signal %d: stopping", signum)
        stop.set()

    for sig in (signal.SIGINT, signal.SIGTERM):
        previous[sig] = signal.signal(sig, handler)
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


def wait_for(predicate: Callable[[], bool], node: Node, timeout_s: float,
             step_s: float = 0.05) -> bool:
    """Poll ``predicate`` (each time after ``node.wait``) until it holds, the node is stopped, or
    ``timeout_s`` passed."""
    import time

    end = time.monotonic() + timeout_s
    while not node.stop.is_set():
        if predicate():
            return True
        left = end - time.monotonic()
        if left <= 0:
            return False
        node.wait(min(step_s, left))
    return False

"""Discovery stays on this host by default: two loopback-only nodes find each other, and a node
that opened a network interface (as a default ROS 2 node on the LAN would use) does not find a
loopback-only one. Counts of matched endpoints, no timing decides."""

from __future__ import annotations

import shutil
import subprocess
import sys

import pytest

pytest.importorskip("cyclonedds")
pytestmark = pytest.mark.ros2

from ros2_helpers import REPO, free_domain_id, node_env  # noqa: E402

PROBE = """
import os, sys, time
from mapf_env.ros2.dds import Node
from mapf_env.ros2 import messages as m
iface = None if sys.argv[2] == "-" else sys.argv[2]
n = Node("probe", domain_id=int(sys.argv[1]), interface=iface)
p = n.publisher("/probe", m.Position); s = n.subscription("/probe", m.Position)
me, heard, seen = os.getpid(), False, (0, 0)
end = time.monotonic() + float(sys.argv[3])
# until the other process's sample arrives, then a little longer so that it hears ours
while time.monotonic() < end and not heard:
    if p.matched >= 2:
        p.publish(m.Position(pos_x=me))
    n.wait(0.1)
    heard = any(x.pos_x != me for x in s.take())
    seen = max(seen, (p.matched - 1, s.matched - 1))   # the other's endpoints (minus our own)
linger = time.monotonic() + 2.0
while heard and time.monotonic() < linger:
    p.publish(m.Position(pos_x=me))
    n.wait(0.1)
print(*seen)   # the most endpoints of the other process seen at once
"""


def _network_interface() -> str | None:
    ip = shutil.which("ip")
    if ip is None:
        return None
    out = subprocess.run([ip, "-4", "-o", "addr"], capture_output=True, text=True).stdout
    names = [line.split()[1] for line in out.splitlines() if len(line.split()) > 1]
    return next((n for n in names if n != "lo"), None)


def _pair(first: str, second: str, wait_s: float) -> list[tuple[int, int]]:
    domain = str(free_domain_id())
    procs = [subprocess.Popen([sys.executable, "-c", PROBE, domain, iface, str(wait_s)],
                              cwd=REPO, env=node_env(), stdout=subprocess.PIPE, text=True)
             for iface in (first, second)]
    try:
        outs = [p.communicate(timeout=120)[0] for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
    return [tuple(map(int, out.split())) for out in outs]


def test_discovery__loopback_nodes_find_each_other():
    assert _pair("-", "-", 30.0) == [(1, 1), (1, 1)]


def test_discovery__a_network_node_does_not_find_a_loopback_one():
    iface = _network_interface()
    if iface is None:
        pytest.skip("no network interface besides loopback")
    assert _pair("-", iface, 6.0) == [(0, 0), (0, 0)]

"""The start handshake's probe forwarding (``StartHandshake.on_probe``), on a stand-in for the node.

A forwarding node (transfer, beam) must prove its own output before any probe goes on: at its first probe
it publishes the priming probe (number 0) and waits for every reader to acknowledge it, and forwards only
the probes that arrive after that. So no probe returns to the MSD node, and sample 0 is not sent, while a
node of the ring may still be waiting (a wait during the run would overflow its input queue). The graph tests
run the whole handshake over DDS; this checks the order of the steps exactly.
"""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import pytest

from rtds_common.start_handshake import PRIMING_PROBE, StartHandshake

pytestmark = pytest.mark.unit  # no process, namespace or ROS graph (tests/conftest.py)


class StandIn(SimpleNamespace):
    """What on_probe uses of a node, with a log of what it did."""

    def __init__(self, forwards: bool, acknowledged: bool = True, clock_known: bool = True) -> None:
        super().__init__(probe_forward="output" if forwards else None, output_acknowledged=False,
                         probes_returned={}, log=[], acknowledged=acknowledged, clock_known=clock_known)

    def clock_settled(self) -> bool:
        return bool(self.clock_known)

    def publish_probe(self, publisher: Any, number: int) -> None:
        self.log.append(("publish", publisher, number))

    def await_acknowledged(self, publisher: Any) -> bool:
        self.log.append(("await", publisher))
        return bool(self.acknowledged)


def probe(node: StandIn, number: int) -> None:
    StartHandshake.on_probe(node, number)  # type: ignore[arg-type]


def test_a_forwarding_node_primes_and_waits_before_it_forwards_any_probe() -> None:
    node = StandIn(forwards=True)
    probe(node, 1)
    assert node.log == [("publish", "output", PRIMING_PROBE), ("await", "output")]
    assert node.probes_returned == {}  # probe 1 went nowhere: the origin sends another
    probe(node, 2)
    probe(node, 3)
    assert node.log[2:] == [("publish", "output", 2), ("publish", "output", 3)]  # no further wait
    assert sorted(node.probes_returned) == [2, 3]


def test_a_forwarding_node_forwards_no_probe_before_its_offset_to_the_msd_clock_is_known() -> None:
    node = StandIn(forwards=True, clock_known=False)
    probe(node, 1)  # primes its output
    probe(node, 2)  # output acknowledged, clock offset not yet known: not forwarded
    assert node.log == [("publish", "output", PRIMING_PROBE), ("await", "output")]
    assert node.probes_returned == {}
    node.clock_known = True
    probe(node, 3)
    assert node.log[2:] == [("publish", "output", 3)] and sorted(node.probes_returned) == [3]


def test_a_forwarding_node_whose_readers_do_not_acknowledge_primes_again() -> None:
    node = StandIn(forwards=True, acknowledged=False)  # await_acknowledged timed out (failure set by it)
    probe(node, 1)
    probe(node, 2)
    assert node.log == [("publish", "output", PRIMING_PROBE), ("await", "output")] * 2
    assert node.probes_returned == {}


def test_the_origin_forwards_nothing_and_notes_each_probe_back() -> None:
    node = StandIn(forwards=False)
    probe(node, 1)
    probe(node, 1)
    probe(node, 2)
    assert node.log == [] and sorted(node.probes_returned) == [1, 2]
    assert PRIMING_PROBE == 0  # the MSD node numbers its probes from 1: a priming probe never counts as back

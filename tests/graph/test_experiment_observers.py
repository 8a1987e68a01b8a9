"""rtds_experiment's observer overrides: each loop node waits for every process of this run that reads its
outputs (the recorder; the sensors and the numerical model's DOFs only with a bag; analysis_node on what it
reads: interface_command, interface_force, load_cell, encoder, not actuator_command). Too few and an observer
misses the first samples (tests/graph/test_delay_estimation.py); too many and the node never starts (peers not
matched). And its safety parameters with a lab driver."""

from __future__ import annotations

import pytest

from rtds_bringup.cli import safety_parameters
from rtds_bringup.graph import UsageError, observer_overrides

pytestmark = pytest.mark.unit  # no process, namespace or ROS graph (tests/conftest.py)


def _values(name: str, online_analysis: bool, bag: bool) -> dict[str, int]:
    overrides = observer_overrides(name, online_analysis, bag)
    assert overrides[::2] == ["-p"] * (len(overrides) // 2)
    return {key: int(value) for key, value in (item.split(":=") for item in overrides[1::2])}


@pytest.mark.parametrize(("online_analysis", "bag"), [(False, True), (True, True), (False, False), (True, False)])
def test_each_node_waits_for_the_observers_of_its_outputs(online_analysis: bool, bag: bool) -> None:
    analysed = int(online_analysis)
    assert _values("msd_node", online_analysis, bag) == {"observers": 1 + analysed, "state_observers": int(bag)}
    assert _values("transfer_node", online_analysis, bag) == {"observers": 1}
    assert _values("beam_node", online_analysis, bag) == {"observers": 1 + analysed,
                                                          "sensor.observers": int(bag) + analysed}
    assert _values("analysis_node", online_analysis, bag) == {}


def test_a_lab_driver_makes_the_transfer_node_read_the_load_cell_itself_and_refuses_no_safety() -> None:
    assert safety_parameters(False, []) == {}
    assert safety_parameters(False, ["driver:=emulated", "beam_model:=fe"]) == {}
    assert safety_parameters(False, ["driver:=lab_daq:Rig"]) == {"safety.independent_force_check": True}
    assert safety_parameters(True, ["driver:=emulated"]) == {"safety.enabled": False}
    with pytest.raises(UsageError, match="not with a lab driver"):
        safety_parameters(True, ["driver:=lab_daq:Rig"])

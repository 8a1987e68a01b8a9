"""rtds_analysis.theory_comparison: the theory an analysis compares with, at the loop delay it measured."""

from __future__ import annotations

import math

import pytest
from synthetic import PARAMETERS

from rtds_analysis.theory_comparison import theory, theory_at_loop_delay
from rtds_core.parameters import parameters_from_mapping

pytestmark = pytest.mark.unit  # no process, namespace or ROS graph (tests/conftest.py)


def test_a_loop_delay_the_theory_takes_gives_the_theory_itself() -> None:
    params = parameters_from_mapping(PARAMETERS)
    predicted, note = theory_at_loop_delay(params, 0.0185)
    assert note is None and predicted == theory(params, 0.0185)


@pytest.mark.parametrize("delay", [0.0, -0.001, math.nan, math.inf])
def test_a_loop_delay_the_theory_refuses_is_a_note_not_an_error(delay: float) -> None:
    """A tracking delay J1 of zero samples (or a measurement gone wrong) must not end rtds_analyze or the online
    analysis node: the theory is left out and the reason reported."""
    with pytest.raises(ValueError):
        theory(parameters_from_mapping(PARAMETERS), delay)
    predicted, note = theory_at_loop_delay(parameters_from_mapping(PARAMETERS), delay)
    assert predicted is None and note is not None
    assert note.startswith(f"no theory at the loop delay {delay:g}: ") and "\n" not in note

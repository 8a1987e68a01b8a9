"""rtds_experiment records a bag; rtds_analyze on it recovers the theory's dynamics from the data.

paper_section5 in stepped mode through the node graph (three processes), recorded by rtds_experiment into
an MCAP bag; the installed ``rtds_analyze BAG --json`` (a separate process) analyses it. Checked against
rtds_core's theory computed here (rightmost root, exact forced amplitude), which the analysis does not use
for what it measures: the identified roots come from a matrix-pencil fit of the recorded free response (the
theory is only matched to them afterwards), the growth rate from its envelope, the amplitude from a
least-squares fit at the forcing frequency.
"""

from __future__ import annotations

import json
import math
import subprocess
from pathlib import Path

import numpy as np
import pytest
from harness import INSTALL, preset_parameters, run_experiment, single_mode_loop

from rtds_analysis.run_data import read_run
from rtds_core.parameters import EquationParameters
from rtds_core.response import exact_steady_response
from rtds_core.stability import rightmost_roots

pytestmark = pytest.mark.deadline_free  # every run is stepped: it may share the machine (scripts/test.sh)

ANALYZE = INSTALL / "rtds_analysis" / "lib" / "rtds_analysis" / "rtds_analyze"


def analyse(bag: Path, out: Path) -> dict[str, object]:
    result = subprocess.run([str(ANALYZE), str(bag), "--json", "--out", str(out)], capture_output=True, text=True,
                            timeout=300)
    assert result.returncode == 0, result.stderr[-2000:]
    summary: dict[str, object] = json.loads(result.stdout.strip().splitlines()[-1])
    return summary


def theory(delay: float) -> tuple[complex, float]:
    params = preset_parameters("paper_section5", delay)
    assert isinstance(params, EquationParameters)
    loop = single_mode_loop(params)
    root = complex(rightmost_roots(loop, delay, count=1).roots[0])
    return root, float(exact_steady_response(loop, params.alpha_star, params.omega, delay).amplitude)


@pytest.mark.parametrize(("delay", "duration"), [(0.2, 300.0), (0.9, 40.0)])
def test_bag_of_the_graph_analysed_against_the_theory(tmp_path: Path, ros_domain_id: int, delay: float,
                                                      duration: float) -> None:
    # 0.9 grows: the analysis of that growth needs the whole run (--no-safety; the guard would stop it)
    run = run_experiment(tmp_path / "run", ros_domain_id, "paper_section5", delay, duration, safety=delay < 0.43)
    run.check_completed()
    bag = Path(run.summary["bag"])
    assert bag.parent == tmp_path / "run" and (bag / "metadata.yaml").is_file()
    samples = int(run.summary["samples"])
    recorded = read_run(bag, progress=False)  # every sample of the run is in the bag, once
    assert recorded.commanded.size == samples + 1 and np.all(np.isfinite(recorded.commanded))
    assert run.summary["bag_counts"]["/interface_command"] == recorded.messages_by_topic["/interface_command"]
    summary = analyse(bag, tmp_path / "analysis")
    root, amplitude = theory(delay)
    identified = summary["identified_root"]
    assert isinstance(identified, dict)
    print(f"\ndelay {delay}: regime {summary['regime']}, growth {summary['growth_rate']:.5f}, identified root "
          f"{identified['real']:.5f}{identified['imag']:+.5f}i, theory {root.real:.5f}{root.imag:+.5f}i; "
          f"steady amplitude {summary['steady_amplitude']} (theory {amplitude:.6g}); J1 "
          f"{summary['tracking']['J1_ms']:.3f} (x 1e-3 time units)")  # type: ignore[index]
    assert summary["forcing_frequency"] == pytest.approx(5.0 / (2 * math.pi))
    assert summary["loop_delay"] == pytest.approx(delay)
    assert summary["theory_root"] == pytest.approx({"real": root.real, "imag": root.imag})
    # the identified root: within 2 % (growth rate and frequency) of the theory's rightmost root
    assert identified["real"] == pytest.approx(root.real, rel=0.02)
    assert identified["imag"] == pytest.approx(root.imag, rel=0.02)
    # every identified root next to its nearest theory root, the first one the rightmost
    quality = summary["fit_quality"]
    assert isinstance(quality, dict) and quality["trustworthy"] is True, quality
    roots = summary["identified_roots"]
    assert isinstance(roots, list) and roots[0]["real"] == identified["real"]
    assert roots[0]["theory_match"] == pytest.approx({"real": root.real, "imag": root.imag})
    assert roots[0]["relative_error"] < 0.02
    free = summary["free_oscillation"]
    assert isinstance(free, dict)
    if root.real > 0:
        assert summary["regime"] == "growing" and summary["steady_amplitude"] is None
        assert summary["growth_rate"] == pytest.approx(root.real, rel=0.02)
        # the Hopf mode: next to the forcing (0.833 and 0.796 cycles/unit), from the identified root
        assert free["state"] == "growing" and summary["hopf_frequency_source"] == "identified root"
        assert summary["hopf_frequency"] == pytest.approx(root.imag / (2 * math.pi), rel=0.02)
    else:
        assert summary["regime"] == "periodic"
        assert summary["steady_amplitude"] == pytest.approx(amplitude, rel=0.01)
        assert free["state"] == "decaying" and summary["hopf_frequency"] is None

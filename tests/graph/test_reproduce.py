"""rtds_reproduce: claims checked through the node graph, with verdicts computed from the runs.

Runs two claim groups (section 5 at delays 0.9 and 1.2 through the graph; the tip-mass variant, theory
only) and checks the report against rtds_core computed here. The full report is regenerated with
``rtds_reproduce --out docs/reproduction --prune`` (about 10 minutes), not in the tests.
"""

from __future__ import annotations

import json
import math
import subprocess
from pathlib import Path

import pytest
from harness import INSTALL, run_isolated

from rtds_core.characteristic import BETA_1_POW4, SingleModeLoop
from rtds_core.stability import rightmost_roots

pytestmark = pytest.mark.deadline_free  # every run is stepped: it may share the machine (scripts/test.sh)

REPRODUCE = INSTALL / "rtds_bringup" / "lib" / "rtds_bringup" / "rtds_reproduce"


def test_section5_growth_claims_and_the_tip_mass_variant(tmp_path: Path, ros_domain_id: int) -> None:
    out = tmp_path / "reproduction"
    result = run_isolated([str(REPRODUCE), "--out", str(out), "--only", "tip-mass,s5-unstable", "--domain-id",
                           str(ros_domain_id), "--json", "--prune"], 400.0, listing=tmp_path / "shm.txt")
    assert result.returncode == 0, result.stderr[-3000:]
    summary = json.loads(result.stdout.strip().splitlines()[-1])
    rows = {row["id"]: row for row in summary["rows"]}
    assert list(rows) == ["S5-2", "S5-3", "V-1"]  # report order, whatever the order of --only
    loop = SingleModeLoop(0.003, 5.4, 0.6, 0.6 * BETA_1_POW4)
    root9 = complex(rightmost_roots(loop, 0.9, count=1).roots[0])
    root12 = complex(rightmost_roots(loop, 1.2, count=1).roots[0])
    saved = json.loads((out / "reproduction.json").read_text())
    runs = saved["runs"]
    assert runs["s5_tau0.9"]["regime"] == runs["s5_tau1.2"]["regime"] == "growing"
    assert runs["s5_tau0.9"]["growth_rate"] == pytest.approx(root9.real, rel=0.02)
    assert runs["s5_tau1.2"]["growth_rate"] == pytest.approx(root12.real, rel=0.02)
    assert runs["s5_tau0.9"]["samples_run"] == 30000 and runs["s5_tau1.2"]["samples_run"] == 40000
    # the verdicts follow from the numbers: unstable at 0.9 (only partly: linear growth, no bounded orbit);
    # 1.2 grows more slowly than 0.9 in the theory, against the paper's "fast growth"
    assert root9.real > root12.real > 0
    assert rows["S5-2"]["verdict"] == "partly reproduced"
    assert rows["S5-3"]["verdict"] == "partly reproduced" and "slower" in rows["S5-3"]["why"]
    assert f"{root9.real:.4g}" in rows["S5-2"]["theory"]
    # the Hopf mode at 0.9 next to the forcing: its frequency from the identified root, in the verdict's row
    hopf9 = root9.imag / (2 * math.pi)
    assert runs["s5_tau0.9"]["hopf_frequency"] == pytest.approx(hopf9, rel=0.02)
    assert runs["s5_tau0.9"]["hopf_frequency_source"] == "identified root"
    assert "(from the identified root;" in rows["S5-2"]["graph"]
    assert rows["V-1"]["verdict"] == "not reproduced"
    report = (out / "REPRODUCTION.md").read_text()
    assert "| S5-2 |" in report and "| V-1 |" in report and "## Graph runs" in report
    for row in summary["rows"]:
        for figure in row["figures"]:
            assert (out / figure).is_file(), figure
    assert (out / "figures" / "variant_tip_mass.png").stat().st_size > 10_000
    left = {str(p.relative_to(out)) for p in (out / "runs").rglob("*") if p.is_file()}  # --prune
    assert left and left == {f for row in summary["rows"] for f in row["figures"] if f.startswith("runs/")}


def test_unknown_claim_group_is_refused_in_one_line(tmp_path: Path) -> None:
    result = subprocess.run([str(REPRODUCE), "--out", str(tmp_path / "r"), "--only", "s5-periodic,nonsense"],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [result.stderr.strip()] and "nonsense" in result.stderr
    assert not (tmp_path / "r" / "REPRODUCTION.md").exists()

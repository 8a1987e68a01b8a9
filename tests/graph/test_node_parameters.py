"""Each node executable refuses a bad configuration before joining the graph: exit status 2 and exactly one
line on stderr, ``<node>: error: ...`` naming the parameter (or the parameter file).

The nodes are the installed executables (what ``ros2 run`` starts), each with the test's ROS_DOMAIN_ID
and LOCALHOST discovery, in its own session with a hard SIGKILL timeout, and with
``startup_timeout_s:=1.0`` so that a node that wrongly accepts the configuration exits on its own
(status 1, "peers not matched") instead of waiting for peers.

Not covered, because it is rcl's behaviour and not the nodes': ``-p msd.mass_kg:=heavy`` *after* a
parameter file that sets ``msd.mass_kg`` is silently dropped by rcl's YAML override parser (the file's
double wins; a string over a string, or an integer over a string, does override), so the node cannot see
it; the wrong type is therefore tested without a file and inside a file.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import os
from pathlib import Path

import pytest
from harness import CONFIG, INSTALL, ProcessResult, run_isolated

EXECUTABLES = {
    "msd_node": INSTALL / "rtds_msd_model" / "lib" / "rtds_msd_model" / "msd_node",
    "transfer_node": INSTALL / "rtds_transfer" / "lib" / "rtds_transfer" / "transfer_node",
    "beam_node": INSTALL / "rtds_beam_emulator" / "lib" / "rtds_beam_emulator" / "beam_node",
}
SI = str(CONFIG / "paper_experiment.yaml")
EQUATION = str(CONFIG / "paper_section5.yaml")
MISSING = "/nonexistent/rtds-test/missing.yaml"
PROCESS_TIMEOUT_S = 90.0


@dataclasses.dataclass(frozen=True)
class Case:
    name: str
    args: tuple[str, ...]  # after --ros-args
    names: str  # what the error line must contain (parameter name or file)
    nodes: tuple[str, ...] = tuple(EXECUTABLES)


def write_files(folder: Path) -> dict[str, str]:
    folder.mkdir(parents=True, exist_ok=True)
    wrong_type = folder / "wrong_type.yaml"
    wrong_type.write_text(Path(SI).read_text().replace("mass_kg: 5.0", "mass_kg: heavy"))
    assert "mass_kg: heavy" in wrong_type.read_text()
    malformed = folder / "malformed.yaml"
    malformed.write_text("/**:\n  ros__parameters:\n    msd: [mass_kg: 5.0\n")
    return {"wrong_type": str(wrong_type), "malformed": str(malformed)}


def cases(files: dict[str, str]) -> list[Case]:
    return [
        Case("out_of_range", ("--params-file", SI, "-p", "sample_period_s:=5.0"), "sample_period_s"),
        Case("out_of_range_int", ("--params-file", SI, "-p", "min_subscribers:=99"), "min_subscribers"),
        Case("wrong_type", ("-p", "msd.mass_kg:=heavy"), "msd.mass_kg"),
        Case("wrong_type_in_file", ("--params-file", files["wrong_type"]), "msd.mass_kg"),
        Case("invalid_mode", ("--params-file", SI, "-p", "mode:=fast"), "mode"),
        Case("delay_below_one_sample_si", ("--params-file", SI, "-p", "transfer.delay_s:=0.0005"), "transfer.delay_s"),
        Case("delay_below_one_sample_equation", ("--params-file", EQUATION, "-p", "equation.delay:=0.0005"),
             "equation.delay"),
        Case("bogus_units", ("--params-file", SI, "-p", "units:=bogus"), "units"),
        Case("missing_params_file", ("--params-file", MISSING), MISSING),
        Case("malformed_params_file", ("--params-file", files["malformed"]), files["malformed"]),
        Case("duration_out_of_range", ("--params-file", SI, "-p", "duration_s:=-1.0"), "duration_s", ("msd_node",)),
        Case("duration_zero", ("--params-file", SI, "-p", "duration_s:=0.0"), "duration_s", ("msd_node",)),
        Case("duration_below_one_sample", ("--params-file", SI, "-p", "duration_s:=0.0004"), "duration_s",
             ("msd_node",)),
        Case("fe_element_count", ("--params-file", SI, "-p", "fe.element_count:=500"), "fe.element_count",
             ("beam_node",)),
        Case("beam_model", ("--params-file", SI, "-p", "beam_model:=plate"), "beam_model", ("beam_node",)),
        Case("safety_factor", ("--params-file", SI, "-p", "safety.limit_factor:=-2.0"), "safety.limit_factor",
             ("transfer_node",)),
        Case("safety_enabled_type", ("--params-file", SI, "-p", "safety.enabled:=maybe"), "safety.enabled",
             ("transfer_node",)),
        Case("safe_position_beyond_limit", ("--params-file", SI, "-p", "safety.safe_position:=0.5"),
             "safety.safe_position", ("transfer_node",)),
        Case("watchdog_out_of_range", ("--params-file", SI, "-p", "watchdog_timeout_s:=-1.0"), "watchdog_timeout_s"),
    ]


class Refusals:
    """All (case, node) processes, started together (3 at a time) by the first test that needs one."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.files = write_files(folder / "files")
        self.cases = {case.name: case for case in cases(self.files)}
        self.results: dict[tuple[str, str], ProcessResult] | None = None

    def get(self, case: str, node: str, domain_id: int) -> ProcessResult:
        if self.results is None:
            env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                       OPENBLAS_NUM_THREADS="1", PYTHONUNBUFFERED="1")
            jobs = [(c.name, n) for c in self.cases.values() for n in c.nodes]

            def start(job: tuple[str, str]) -> ProcessResult:
                name, executable = job
                argv = [str(EXECUTABLES[executable]), "--ros-args", *self.cases[name].args,
                        "-p", "startup_timeout_s:=1.0"]
                return run_isolated(argv, PROCESS_TIMEOUT_S, env=env,
                                    listing=self.folder / f"{name}-{executable}.shm")

            with concurrent.futures.ThreadPoolExecutor(max_workers=3) as pool:
                self.results = dict(zip(jobs, pool.map(start, jobs), strict=True))
        return self.results[(case, node)]


@pytest.fixture(scope="module")
def refusals(tmp_path_factory: pytest.TempPathFactory) -> Refusals:
    return Refusals(tmp_path_factory.mktemp("refusals"))


CASE_NODES = [(c.name, n) for c in cases({"wrong_type": "", "malformed": ""}) for n in c.nodes]


@pytest.mark.parametrize(("case", "node"), CASE_NODES, ids=[f"{n}-{c}" for c, n in CASE_NODES])
def test_node_refuses_bad_configuration_with_one_line(refusals: Refusals, ros_domain_id: int, case: str,
                                                      node: str) -> None:
    result = refusals.get(case, node, ros_domain_id)
    expected = refusals.cases[case].names
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    shown = "\n".join(lines[:12])
    assert not result.leftovers
    assert result.returncode == 2, f"{node} {case}: exit {result.returncode}, stderr:\n{shown}"
    assert len(lines) == 1, f"{node} {case}: {len(lines)} stderr lines:\n{shown}"
    assert lines[0].startswith(f"{node}: error: "), lines[0]
    assert expected in lines[0], f"{node} {case}: {expected!r} not named in {lines[0]!r}"
    assert result.stdout.strip() == ""


HELP_EXECUTABLES = {**EXECUTABLES,
                    "recorder_node": INSTALL / "rtds_analysis" / "lib" / "rtds_analysis" / "recorder_node",
                    "analysis_node": INSTALL / "rtds_analysis" / "lib" / "rtds_analysis" / "analysis_node"}


@pytest.mark.parametrize("node", sorted(HELP_EXECUTABLES))
def test_node_help_prints_the_usage_and_starts_nothing(node: str, ros_domain_id: int) -> None:
    """``<node> --help`` answers (no ROS context, no waiting for peers: before, msd_node started a node and
    failed 30 s later) and exits 0."""
    result = run_isolated([str(HELP_EXECUTABLES[node]), "--help"], 60.0)
    assert result.returncode == 0 and not result.leftovers, result.stderr[-2000:]
    assert result.stdout.startswith(f"usage: {node} [-h] [--ros-args --params-file"), result.stdout[:200]
    assert f"{node}: " in result.stdout and "-p NAME:=VALUE" in result.stdout  # its docstring, the parameters


PARAMETER_CLIENT = Path(__file__).resolve().parent / "parameter_client.py"


def test_parameter_services_answer_during_a_realtime_run(tmp_path: Path, ros_domain_id: int) -> None:
    """``ros2 param get`` and ``ros2 lifecycle get`` on a running node: GetParameters and GetState on each loop
    node, 1 s into a real-time run, are answered within 4 s (the value the node runs with, "active"), and the run
    still completes (before, the lean loop served neither during an autostarted run: no answer)."""
    import json
    import shlex

    from conftest import TEST_WATCHDOG_TIMEOUT_S
    from harness import PYTHON

    experiment = INSTALL / "rtds_bringup" / "lib" / "rtds_bringup" / "rtds_experiment"
    out = tmp_path / "run"
    run = [str(experiment), "--preset", SI, "--mode", "realtime", "--duration", "5", "--domain-id", str(ros_domain_id),
           "--out", str(out), "--json", "--no-bag", "--ros-param", f"watchdog_timeout_s:={TEST_WATCHDOG_TIMEOUT_S!r}"]
    client = [str(PYTHON), str(PARAMETER_CLIENT), "--name", "transfer.delay_s", "--after-samples", "1000",
              "/msd_node", "/transfer_node", "/beam_node"]
    script = (f"export ROS_DOMAIN_ID={ros_domain_id} ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST; "
              f"{shlex.join(client)} > {shlex.quote(str(tmp_path / 'answers.json'))} & "
              f"{shlex.join(run)}; code=$?; wait; exit $code")
    result = run_isolated(["bash", "-c", script], 150.0)
    answers = json.loads((tmp_path / "answers.json").read_text().strip().splitlines()[-1])["answers"]
    assert answers == {name: {"value": 0.017, "seconds": answers[name]["seconds"], "state": "active"}
                       for name in ("/msd_node", "/transfer_node", "/beam_node")}, answers
    summary = json.loads((out / "summary.json").read_text())
    assert result.returncode == 0 and summary["ok"], summary.get("stop_reason")

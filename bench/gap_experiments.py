"""Where the stepped one-sample-delay gap (graph period / bare-ring round trip, BENCHMARKS.md row 6) goes:
side-by-side experiments, and the cold-cache cost of one hop's pieces.

    .venv/bin/python bench/gap_experiments.py [--pairs 6] [--samples 5000] [--skip-graph]

Diagnostic for the README's "Where the gap goes" (not a goal of its own). Each round runs, one after the other:

* ``ring``: the bare ring (``bench_graph.run_ring``: ring_peer.py, LeanLoop, LOOP_QOS, raw bytes forwarded);
* ``ring, node imports``: the same ring whose processes first import what the node processes import
  (rtds_common.loop_node, rtds_core.closed_loop: numpy, scipy, numba), through a ``sitecustomize`` on
  PYTHONPATH: does the size of a process slow its hops?
* ``graph``: the three nodes alone, d = 1 (``bench_graph.nodes_stepped``), sensor topics off;
* ``graph, safety off``: the same with ``safety.enabled:=false``: transfer_node does not read
  ``interface_force`` (the 4th delivery per sample that the ring does not have);
* ``graph, gc frozen``: the same with ``gc.collect(); gc.freeze()`` before the run (a ``sitecustomize`` wraps
  ``LoopNode.start_run``): does the collector cost?

Medians over the rounds, and each variant against ``ring`` / ``graph`` of the same rounds. Then, in this
process, the hot and the cold time of one decode (``decode_one_point``), one MSD step (``MsdStepper.advance``)
and one encode (``encode_one_point``): cold = after summing a 16 MB array, which evicts the caches as a node
process's sleep between two messages does (only more thoroughly); medians of 400 calls.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import textwrap
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from bench_graph import nodes_stepped, run_ring

HEAVY_IMPORTS = textwrap.dedent('''
    import sys
    if sys.argv and sys.argv[0].endswith("ring_peer.py"):
        import rtds_common.loop_node  # noqa: F401  the node processes' imports
        import rtds_core.closed_loop  # noqa: F401
''')

GC_FREEZE = textwrap.dedent('''
    import sys
    from importlib.abc import MetaPathFinder

    def _patch(module):
        start_run = module.LoopNode.start_run

        def frozen_start_run(self):
            import gc
            gc.collect()
            gc.freeze()
            return start_run(self)
        module.LoopNode.start_run = frozen_start_run

    class _AfterImport(MetaPathFinder):
        def find_spec(self, name, path, target=None):
            if name != "rtds_common.loop_node":
                return None
            sys.meta_path.remove(self)
            import importlib.util
            spec = importlib.util.find_spec(name)
            execute = spec.loader.exec_module

            def exec_module(module):
                execute(module)
                _patch(module)
            spec.loader.exec_module = exec_module
            return spec

    if sys.argv and sys.argv[0].endswith("_node"):
        sys.meta_path.insert(0, _AfterImport())
''')


def _hook(folder: Path, source: str) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "sitecustomize.py").write_text(source)
    return folder


def side_by_side(pairs: int, samples: int, work: Path) -> dict[str, list[float]]:
    heavy = _hook(work / "heavy", HEAVY_IMPORTS)
    frozen = _hook(work / "gc_freeze", GC_FREEZE)
    figures: dict[str, list[float]] = {"ring": [], "ring, node imports": [], "graph": [], "graph, safety off": [],
                                       "graph, gc frozen": []}

    def graph(name: str, **kwargs: Any) -> float:
        run = nodes_stepped(1, samples, False, work / f"{name}_{len(figures['graph'])}", **kwargs)
        return 1e6 / run["samples_per_s"] if run.get("ok") and run["samples_per_s"] > 0 else float("nan")

    for pair in range(pairs):
        figures["ring"].append(float(run_ring(samples).get("mean_round_trip_us", float("nan"))))
        figures["ring, node imports"].append(float(run_ring(samples, pythonpath=heavy).get("mean_round_trip_us",
                                                                                            float("nan"))))
        figures["graph, safety off"].append(graph("safety_off", extra_overrides=["-p", "safety.enabled:=false"]))
        figures["graph, gc frozen"].append(graph("gc_frozen", pythonpath=frozen))
        figures["graph"].append(graph("graph"))
        print(f"[gap] round {pair + 1}: " + ", ".join(f"{k} {v[-1]:.0f} us" for k, v in figures.items()),
              file=sys.stderr, flush=True)
    return figures


def cold_and_hot() -> dict[str, tuple[float, float]]:
    from rtds_common import trajectory_codec as codec
    from rtds_common.topics import JOINT_NAME
    from rtds_core.closed_loop import loop_from_equation
    from rtds_core.parameters import EquationParameters

    force = codec.encode_one_point(1_000_000, 0, JOINT_NAME, position=0.1, effort=0.5)
    codec.decode_trajectory(force)  # the layout is learnt, as a node does with its first message
    msd = loop_from_equation(EquationParameters(zeta=0.003, kappa=5.4, mu_star=0.6, alpha_star=1.0, omega=5.0,
                                                delay=0.001), 1e-3).msd
    msd.start(0.0)
    sweep = np.ones(16 * 1024 * 1024 // 8)

    def cold(call: Callable[[], object], n: int = 400) -> float:
        times = []
        for _ in range(n):
            sweep.sum()
            start = time.perf_counter_ns()
            call()
            times.append(time.perf_counter_ns() - start)
        return statistics.median(times) / 1e3

    def hot(call: Callable[[], object], n: int = 5000) -> float:
        for _ in range(100):
            call()
        start = time.perf_counter_ns()
        for _ in range(n):
            call()
        return (time.perf_counter_ns() - start) / n / 1e3

    pieces: dict[str, Callable[[], object]] = {
        "decode (decode_one_point, interface_force)": lambda: codec.decode_one_point(force, "", JOINT_NAME),
        "MSD step (MsdStepper.advance)": lambda: msd.advance(0.1),
        "encode (encode_one_point, interface_command)": lambda: codec.encode_one_point(1_000_000, 0, JOINT_NAME,
                                                                                       0.1, 0.2, 0.3),
        "an empty call": lambda: None,
    }
    return {name: (hot(call), cold(call)) for name, call in pieces.items()}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--pairs", type=int, default=6)
    parser.add_argument("--samples", type=int, default=5000)
    parser.add_argument("--skip-graph", action="store_true", help="only the cold/hot table")
    args = parser.parse_args(argv)
    if not args.skip_graph:
        with tempfile.TemporaryDirectory(prefix="rtds_gap_") as folder:
            figures = side_by_side(args.pairs, args.samples, Path(folder))
        medians = {k: statistics.median([v for v in values if v == v] or [float("nan")])
                   for k, values in figures.items()}
        print("| variant | median period / round trip | per round | against |")
        print("|---|---|---|---|")
        for key, values in figures.items():
            base = "ring" if key.startswith("ring") else "graph"
            print(f"| {key} | {medians[key]:.0f} us | {', '.join(f'{v:.0f}' for v in values)} | "
                  f"{medians[key] / medians[base]:.3f} x {base} |")
        print(f"\ngraph / ring = {medians['graph'] / medians['ring']:.3f} (medians of {args.pairs} rounds)\n")
    print("| piece | hot | cold (after a 16 MB sweep) |")
    print("|---|---|---|")
    for name, (hot_us, cold_us) in cold_and_hot().items():
        print(f"| {name} | {hot_us:.2f} us | {cold_us:.2f} us |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

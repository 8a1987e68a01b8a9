"""Where a stepped one-sample-delay round trip goes: per hop, the Python work before the answer is published
and the publish call itself, in the live graph and in the bare ring (bench/ring_peer.py) side by side.

    .venv/bin/python bench/hop_timing.py [--samples 10000] [--rounds 2]

Diagnostic for figure 6 of BENCHMARKS.md (graph period / ring round trip at d = 1). Every process of a run
imports a ``sitecustomize`` from a temporary folder (PYTHONPATH) that wraps, once ``rtds_common.runtime``
and ``rclpy.publisher`` are imported, each LeanLoop message handler and ``Publisher.publish`` with
``time.perf_counter`` and writes the timings as JSON at exit. Per process: "work before publish" = from
the handler's start to its first publish (decode, model step, encode: the node's own Python work),
"publish" = the publish call (rclpy + Fast DDS write), p50/p90 over the run (start-up probes included:
a few hundred of many thousand). The timing itself adds about 1 us per hop to both set-ups.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import textwrap
from pathlib import Path
from typing import Any

import numpy as np
from bench_graph import nodes_stepped, run_ring

HOOK = textwrap.dedent('''
    import atexit, json, os, sys, time
    from importlib.abc import MetaPathFinder

    _stats = {"handler": [], "before_publish": [], "publish": []}
    _current = [None]

    def _patch_runtime(runtime):
        subscribe = runtime.LeanLoop._subscribe

        def _subscribe(self, msg_type, topic, handler, with_info, qos, *rest):
            def timed(*args):
                start = _current[0] = time.perf_counter()
                handler(*args)
                _stats["handler"].append(time.perf_counter() - start)
                _current[0] = None
            return subscribe(self, msg_type, topic, timed, with_info, qos, *rest)
        runtime.LeanLoop._subscribe = _subscribe

    def _patch_publisher(module):
        publish = module.Publisher.publish

        def timed_publish(self, msg):
            start = time.perf_counter()
            if _current[0] is not None:
                _stats["before_publish"].append(start - _current[0])
                _current[0] = None
            result = publish(self, msg)
            _stats["publish"].append(time.perf_counter() - start)
            return result
        module.Publisher.publish = timed_publish

    _PATCHES = {"rtds_common.runtime": _patch_runtime, "rclpy.publisher": _patch_publisher}

    class _AfterImport(MetaPathFinder):
        def find_spec(self, name, path, target=None):
            patch = _PATCHES.pop(name, None)
            if patch is None:
                return None
            sys.meta_path.remove(self)
            try:
                import importlib.util
                spec = importlib.util.find_spec(name)
            finally:
                if _PATCHES:
                    sys.meta_path.insert(0, self)
            execute = spec.loader.exec_module

            def exec_module(module):
                execute(module)
                patch(module)
            spec.loader.exec_module = exec_module
            return spec

    sys.meta_path.insert(0, _AfterImport())

    def _dump():
        folder = os.environ.get("RTDS_HOP_TIMING_DIR")
        if folder and _stats["handler"]:
            with open(os.path.join(folder, f"{os.getpid()}.json"), "w") as out:
                json.dump({"program": sys.argv[0], **_stats}, out)
    atexit.register(_dump)
''')


def summarise(folder: Path) -> list[dict[str, Any]]:
    rows = []
    for path in sorted(folder.glob("*.json")):
        data = json.loads(path.read_text())
        row: dict[str, Any] = {"program": Path(data["program"]).name, "messages": len(data["handler"])}
        for key in ("before_publish", "publish", "handler"):
            values = np.asarray(data[key]) * 1e6
            row[key] = {"p50": float(np.percentile(values, 50)), "p90": float(np.percentile(values, 90))} \
                if values.size else None
        rows.append(row)
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--samples", type=int, default=10000)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--ring-codec", action="store_true",
                        help="also the ring whose relays decode and re-encode every message (ring_peer --codec)")
    args = parser.parse_args(argv)
    results: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="rtds_hop_timing_") as temporary:
        hook = Path(temporary) / "hook"
        hook.mkdir()
        (hook / "sitecustomize.py").write_text(HOOK)
        for round_number in range(args.rounds):
            for kind in ("graph", "ring") + (("ring+codec",) if args.ring_codec else ()):
                timings = Path(temporary) / f"{kind}{round_number}"
                timings.mkdir()
                environment = {"RTDS_HOP_TIMING_DIR": str(timings)}
                if kind == "graph":
                    run = nodes_stepped(1, args.samples, False, Path(temporary) / f"logs{round_number}",
                                        pythonpath=hook, extra_env=environment)
                    period = 1e6 / run["samples_per_s"]
                else:
                    run = run_ring(args.samples, codec=kind == "ring+codec", pythonpath=hook, extra_env=environment)
                    period = float(run["mean_round_trip_us"])
                results.append({"kind": kind, "round": round_number, "period_us": period,
                                "processes": summarise(timings)})
    print("| set-up | round | period (round trip) | process | messages | work before publish p50 / p90 | "
          "publish p50 / p90 |")
    print("|---|---|---|---|---|---|---|")
    for result in results:
        for process in result["processes"]:
            before, publish = process["before_publish"], process["publish"]
            print(f"| {result['kind']} | {result['round'] + 1} | {result['period_us']:.0f} us | {process['program']} | "
                  f"{process['messages']} | "
                  + (f"{before['p50']:.0f} / {before['p90']:.0f} us" if before else "-") + " | "
                  + (f"{publish['p50']:.0f} / {publish['p90']:.0f} us" if publish else "-") + " |")
    print(json.dumps(results), file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

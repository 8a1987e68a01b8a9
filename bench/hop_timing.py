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

The second table is the timeline of each hop, from the message info of every message taken (system clock, one
machine): **transit** = DDS reception - source time stamp (the writer's publish until the reader's DDS layer has
it), **pickup** = the take - reception (the node's thread waking up and reaching the take), **react** = the
next hop's source stamp of the answer - this take (the node's work up to its publish). Medians over the run's
last 80 % of messages; a hop's three add up to about a third of the round trip (means and tails aside).

    .venv/bin/python bench/hop_timing.py --samples 5000 --rounds 3 [-p NAME:=VALUE ...]  (graph overrides)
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
    _messages = []  # [topic, source stamp, DDS reception, take] (ns, system clock) of every message taken
    _current = [None]

    def _patch_runtime(runtime):
        subscribe = runtime.LeanLoop._subscribe

        def _take_all(subscription, handler, with_info):
            handle, msg_type, topic = subscription.handle, subscription.msg_type, subscription.topic_name
            while True:
                taken = handle.take_message(msg_type, True)
                if taken is None:
                    return
                info = taken[1]
                _messages.append([topic, info["source_timestamp"], info["received_timestamp"], time.time_ns()])
                if with_info:
                    handler(taken[0], info)
                else:
                    handler(taken[0])
        runtime.LeanLoop._take_all = staticmethod(_take_all)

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
                json.dump({"program": sys.argv[0], **_stats, "messages": _messages}, out)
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


#: the hops of a round trip: (program, input topic), each answered on the next one's input; the first node
#: answers message k with message k + 1 (msd_node: force F_k -> command k + 1; the ring's origin likewise)
GRAPH_CHAIN = (("msd_node", "interface_force"), ("transfer_node", "interface_command"),
               ("beam_node", "actuator_command"))


def ring_chain(folder: Path) -> tuple[tuple[str, str], ...]:
    """The ring's hops (bench_graph.run_ring's topics ..._a, _b, _c): the origin takes _c and answers on _a."""
    topics = sorted({row[0].rsplit("/", 1)[-1] for path in folder.glob("*.json")
                     for row in json.loads(path.read_text())["messages"]})
    return tuple(("ring_peer.py", topic) for topic in topics[2:] + topics[:2])


def timeline(folder: Path, chain: tuple[tuple[str, str], ...]) -> list[dict[str, Any]]:
    """Per hop of ``chain``: median transit, pickup and react (us; module doc)."""
    taken: dict[tuple[str, str], np.ndarray] = {}
    for path in sorted(folder.glob("*.json")):
        data = json.loads(path.read_text())
        program = Path(data["program"]).name
        for topic in {row[0] for row in data["messages"]}:
            rows = [row[1:] for row in data["messages"] if row[0] == topic]
            taken[(program, topic.rsplit("/", 1)[-1])] = np.asarray(rows, dtype=np.int64)
    hops = []
    for i, key in enumerate(chain):
        a, b = taken[key], taken[chain[(i + 1) % len(chain)]]
        n = min(len(a), len(b))
        a, b = a[-n:], b[-n:]
        if i == 0:  # answers message k with k + 1
            a, b = a[:-1], b[1:]
        a, b = a[len(a) // 5:], b[len(b) // 5:]
        hops.append({"program": key[0], "topic": key[1], "messages": len(a),
                     "transit_us": float(np.median(a[:, 1] - a[:, 0]) / 1e3),
                     "pickup_us": float(np.median(a[:, 2] - a[:, 1]) / 1e3),
                     "react_us": float(np.median(b[:, 0] - a[:, 2]) / 1e3)})
    return hops


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--samples", type=int, default=10000)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--ring-codec", action="store_true",
                        help="also the ring whose relays decode and re-encode every message (ring_peer --codec)")
    parser.add_argument("-p", dest="overrides", action="append", default=[], metavar="NAME:=VALUE",
                        help="a parameter override of the graph's nodes (repeatable)")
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
                                        pythonpath=hook, extra_env=environment,
                                        extra_overrides=[item for o in args.overrides for item in ("-p", o)])
                    period = 1e6 / run["samples_per_s"]
                    chain = GRAPH_CHAIN
                else:
                    run = run_ring(args.samples, codec=kind == "ring+codec", pythonpath=hook, extra_env=environment)
                    period = float(run["mean_round_trip_us"])
                    chain = ring_chain(timings)
                results.append({"kind": kind, "round": round_number, "period_us": period,
                                "processes": summarise(timings), "timeline": timeline(timings, chain)})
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
    print()
    print("| set-up | round | period (round trip) | hop (node: input) | transit | pickup | react | sum |")
    print("|---|---|---|---|---|---|---|---|")
    for result in results:
        for hop in result["timeline"]:
            total = hop["transit_us"] + hop["pickup_us"] + hop["react_us"]
            print(f"| {result['kind']} | {result['round'] + 1} | {result['period_us']:.0f} us | {hop['program']}: "
                  f"{hop['topic']} | {hop['transit_us']:.1f} us | {hop['pickup_us']:.1f} us | "
                  f"{hop['react_us']:.1f} us | {total:.1f} us |")
    print(json.dumps(results), file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

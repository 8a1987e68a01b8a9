"""Whole recorded bags through every standard reader: rosbags, mcap_ros2 and rclpy decode every message alike.

Two short runs of the installed ``rtds_experiment`` (the section-6 rig, 17 ms delay): stepped with the FE beam
(multi-point loop batches, beam_profile) and real time with the single-mode beam (one-point messages). Every
message of every topic in each bag is decoded by

* rosbags: ``AnyReader.deserialize`` (its strict CDR reader, what users reach for),
* the ``mcap`` library with ``mcap_ros2``'s decoder (its own MCAP parser and CDR decoder, from the message
  definitions stored in the bag),
* ``rclpy.serialization.deserialize_message`` with the message class (Fast CDR, what a ROS subscriber uses),

and the three decoded values must be equal, field by field (floats bit for bit), for every message.
"""

from __future__ import annotations

import dataclasses
import importlib
import struct
from collections import Counter
from pathlib import Path
from typing import Any

import pytest
from conftest import TEST_WATCHDOG_TIMEOUT_S
from harness import run_experiment
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.serialization import deserialize_message
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

DELAY_S = 0.017
LOOP_TOPICS = ("/interface_command", "/actuator_command", "/interface_force")


def plain(value: Any) -> Any:
    """A decoded message of any of the three readers as nested dicts and lists of ints, strings and floats (as
    their 8 bytes, so NaN compares and nothing is rounded)."""
    if isinstance(value, bool | int | str):
        return value
    if isinstance(value, float):
        return struct.pack("<d", value)
    if isinstance(value, bytes) and len(value) == 1:  # rclpy's `byte` field (DiagnosticStatus.level)
        return value[0]
    if hasattr(value, "tolist"):  # numpy arrays (rosbags), array.array (rclpy)
        return [plain(v) for v in value.tolist()]
    if isinstance(value, list | tuple):
        return [plain(v) for v in value]
    if hasattr(value, "get_fields_and_field_types"):  # rclpy
        names = list(value.get_fields_and_field_types())
    elif dataclasses.is_dataclass(value):  # rosbags: also the type name and the constants (upper case in ROS)
        names = [f.name for f in dataclasses.fields(value) if f.name != "__msgtype__" and not f.name.isupper()]
    else:  # mcap_ros2 (SimpleNamespace subclasses with __slots__)
        names = list(value.__slots__)
    return {name: plain(getattr(value, name)) for name in names}


def message_class(msgtype: str) -> Any:
    package, _, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{package}.msg"), name)


def decode_with_all_readers(bag: Path) -> tuple[Counter[str], dict[str, list[str]]]:
    """(messages per topic, per reader the failures as 'topic: error'); asserts the three readers agree."""
    failures: dict[str, list[str]] = {"rosbags": [], "rclpy": [], "mcap_ros2": []}
    decoded: dict[str, dict[tuple[str, int, bytes], Any]] = {"rosbags": {}, "rclpy": {}, "mcap_ros2": {}}
    counts: Counter[str] = Counter()
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        for connection, timestamp, raw in reader.messages():
            data = bytes(raw)
            key = (connection.topic, timestamp, data)
            counts[connection.topic] += 1
            try:
                decoded["rosbags"][key] = plain(reader.deserialize(raw, connection.msgtype))
            except Exception as error:
                failures["rosbags"].append(f"{connection.topic}: {error}")
            try:
                decoded["rclpy"][key] = plain(deserialize_message(data, message_class(connection.msgtype)))
            except Exception as error:
                failures["rclpy"].append(f"{connection.topic}: {error}")
    (mcap_file,) = bag.glob("*.mcap")
    with mcap_file.open("rb") as stream:
        factory = DecoderFactory()
        seen = 0
        for schema, channel, message in make_reader(stream).iter_messages():
            seen += 1
            key = (channel.topic, message.log_time, bytes(message.data))
            try:
                decoder = factory.decoder_for(channel.message_encoding, schema)
                assert decoder is not None, f"no ros2 decoder for {channel.message_encoding}"
                decoded["mcap_ros2"][key] = plain(decoder(bytes(message.data)))
            except Exception as error:
                failures["mcap_ros2"].append(f"{channel.topic}: {error}")
    assert seen == sum(counts.values())
    if not any(failures.values()):
        assert decoded["rosbags"].keys() == decoded["rclpy"].keys() == decoded["mcap_ros2"].keys()
        different = Counter(key[0] for key, value in decoded["rosbags"].items()
                            if not value == decoded["rclpy"][key] == decoded["mcap_ros2"][key])
        assert not different, f"messages the three readers decode differently, per topic: {dict(different)}"
    return counts, failures


@pytest.mark.parametrize(("mode", "beam", "duration_s"), [("stepped", "fe", 1.0), ("realtime", "single_mode", 2.0)])
def test_every_message_of_a_recorded_bag_decodes_alike_in_rosbags_mcap_ros2_and_rclpy(
        tmp_path: Path, ros_domain_id: int, mode: str, beam: str, duration_s: float) -> None:
    watchdog = [f"watchdog_timeout_s:={TEST_WATCHDOG_TIMEOUT_S!r}"] if mode == "realtime" else []  # conftest.py
    run = run_experiment(tmp_path / "run", ros_domain_id, "paper_experiment", DELAY_S, duration_s, mode=mode,
                         beam=beam, ros_params=watchdog)
    run.check_completed()
    counts, failures = decode_with_all_readers(Path(run.summary["bag"]))
    print(mode, beam, dict(counts))
    expected = {*LOOP_TOPICS, "/load_cell", "/encoder", "/diagnostics", *(["/beam_profile"] if beam == "fe" else [])}
    assert expected <= set(counts), sorted(counts)
    assert all(counts[topic] > 10 for topic in expected - {"/diagnostics"}), dict(counts)
    summary = {reader: dict(Counter(f.split(":")[0] for f in errors)) for reader, errors in failures.items()}
    assert not any(failures.values()), (
        f"messages a reader refuses, per reader and topic: {summary}; first: "
        f"{next(errors[0] for errors in failures.values() if errors)}")

"""rosbag2 writing and reading without a ROS graph: definitions, metadata, MCAP layout, damage, CLI arguments."""

from __future__ import annotations

import struct
import time

import pytest
import yaml
from mcap.reader import make_reader
from rclpy.serialization import serialize_message

from hplan_cli.main import main
from planning_common.interfaces import TOPICS, T
from planning_common.recording import (BagError, BagReader, BagWriter, UnknownMessageType, deserialize,
                                       message_definition, write_bag)
from planning_common.recording.definitions import SEPARATOR, field_dependencies, type_description_hash
from planning_common.recording.offered_qos import DURABILITY_TRANSIENT_LOCAL, DURABILITY_VOLATILE, RELIABILITY_RELIABLE
from planning_common.ros.qos import message_class
from planning_common.ros.samples import planning_message_classes, populated, same_message

T0 = 1_767_225_600_000_000_000  # 2026-01-01 in ns since the epoch
MS = 1_000_000


def _sample(msg_type: str, **kwargs):
    return populated(message_class(msg_type), **kwargs)


def _small_bag(path, *, compression="zstd"):
    """EgoState at 0/10/20 ms, a Route at 5 ms and a Trajectory at 15 ms; returns {topic: message}."""
    messages = {T.EGO_STATE.value: _sample("planning_msgs/msg/EgoState"),
                T.ROUTE.value: _sample("planning_msgs/msg/Route"),
                T.SELECTED.value: _sample("planning_msgs/msg/Trajectory")}
    with BagWriter(path, compression=compression, custom_data={"event": "unit test"}) as writer:
        for offset_ms, topic in ((0, T.EGO_STATE), (5, T.ROUTE), (10, T.EGO_STATE), (15, T.SELECTED), (20, T.EGO_STATE)):
            writer.write(topic.value, messages[topic.value], T0 + offset_ms * MS, publish_time_ns=T0 + offset_ms * MS - 1000)
    return messages


# -- message definitions ---------------------------------------------------------------------------

def test_trajectory_definition_embeds_each_dependency_once():
    text = message_definition("planning_msgs/msg/Trajectory")
    assert text.startswith("# A planned trajectory")  # the top-level .msg text comes first, unheaded
    for dependency in ("planning_msgs/TrajectoryPoint", "std_msgs/Header", "builtin_interfaces/Time"):
        assert text.count(f"\n{SEPARATOR}\nMSG: {dependency}\n") == 1, dependency
    assert text.count("MSG: ") == 3  # nothing else: the three above are all that Trajectory depends on
    assert "float64 steering_rate" in text  # a dependency's own text follows its header


@pytest.mark.parametrize("msg_type", sorted({topic.msg_type for topic in TOPICS.values()}))
def test_every_table_type_definition_parses_with_rosbags(msg_type):
    """rosbags' .msg parser (independent of this code) reads the text and finds every nested type in it."""
    from rosbags.interfaces import Nodetype
    from rosbags.typesys import get_types_from_msg

    types = get_types_from_msg(message_definition(msg_type), msg_type)
    assert msg_type in types
    for name, (_constants, fields) in types.items():
        for field_name, (kind, spec) in fields:
            if kind in (Nodetype.ARRAY, Nodetype.SEQUENCE):
                kind, spec = spec[0]
            if kind == Nodetype.NAME:
                assert spec in types, f"{name}.{field_name} uses {spec}, which is not embedded"


def test_field_dependencies_read_arrays_bounds_and_short_names():
    text = """# comment line
uint8 CONSTANT=3   # constants are primitives
Header header
TrajectoryPoint[] points
geometry_msgs/Point[3] corners
planning_msgs/msg/Route[<=2] routes
string<=8 name
float64[<=4] values
Object   object   # a comment mentioning std_msgs/String
"""
    assert field_dependencies(text, "planning_msgs") == [
        "std_msgs/Header", "planning_msgs/TrajectoryPoint", "geometry_msgs/Point", "planning_msgs/Route",
        "planning_msgs/Object"]


def test_unknown_type_has_no_definition():
    with pytest.raises(UnknownMessageType, match="acme_msgs/msg/Widget.*no .msg file"):
        message_definition("acme_msgs/msg/Widget")


def test_type_hash_comes_from_the_installed_type_description():
    assert type_description_hash("planning_msgs/msg/Trajectory").startswith("RIHS01_")
    assert type_description_hash("acme_msgs/msg/Widget") == ""


# -- what the writer produces --------------------------------------------------------------------

def test_metadata_yaml_has_the_rosbag2_layout(tmp_path):
    _small_bag(tmp_path / "bag")
    info = yaml.safe_load((tmp_path / "bag" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["version"] == 8 and info["storage_identifier"] == "mcap" and info["ros_distro"] == "jazzy"
    assert info["relative_file_paths"] == ["bag_0.mcap"] and (tmp_path / "bag" / "bag_0.mcap").is_file()
    assert info["starting_time"] == {"nanoseconds_since_epoch": T0}
    assert info["duration"] == {"nanoseconds": 20 * MS}
    assert info["message_count"] == 5 and info["files"][0]["message_count"] == 5
    assert info["custom_data"] == {"event": "unit test"}
    topics = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    assert {name: t["message_count"] for name, t in topics.items()} == {
        "/env/ego_state": 3, "/env/route": 1, "/planning/selected": 1}
    route = topics["/env/route"]["topic_metadata"]
    assert route["type"] == "planning_msgs/msg/Route" and route["serialization_format"] == "cdr"
    assert route["type_description_hash"] == type_description_hash("planning_msgs/msg/Route")
    assert isinstance(route["offered_qos_profiles"], str)  # a YAML string inside the YAML, as rosbag2 writes it
    [offer] = yaml.safe_load(route["offered_qos_profiles"])
    assert (offer["reliability"], offer["durability"], offer["depth"]) == (RELIABILITY_RELIABLE, DURABILITY_TRANSIENT_LOCAL, 1)
    [stream] = yaml.safe_load(topics["/env/ego_state"]["topic_metadata"]["offered_qos_profiles"])
    assert stream["durability"] == DURABILITY_VOLATILE


def test_mcap_file_has_ros2_schemas_channels_and_a_summary(tmp_path):
    _small_bag(tmp_path / "bag")
    metadata = yaml.safe_load((tmp_path / "bag" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    qos_by_topic = {t["topic_metadata"]["name"]: t["topic_metadata"]["offered_qos_profiles"]
                    for t in metadata["topics_with_message_count"]}
    with open(tmp_path / "bag" / "bag_0.mcap", "rb") as stream:
        reader = make_reader(stream, validate_crcs=True)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count == 5
        for channel in summary.channels.values():
            schema = summary.schemas[channel.schema_id]
            assert schema.encoding == "ros2msg" and channel.message_encoding == "cdr"
            assert schema.data.decode() == message_definition(schema.name)
            assert channel.metadata["offered_qos_profiles"] == qos_by_topic[channel.topic]
        times = [(m.log_time, m.publish_time) for _s, _c, m in reader.iter_messages(log_time_order=True)]
        assert times[1] == (T0 + 5 * MS, T0 + 5 * MS - 1000)
        [embedded] = [m for m in reader.iter_metadata() if m.name == "rosbag2"]
        assert yaml.safe_load(embedded.metadata["serialized_metadata"]) == metadata


@pytest.mark.parametrize("extreme", [False, True], ids=["values", "extremes"])
def test_every_message_comes_back_identical(tmp_path, extreme):
    """planning_msgs and the standard table types, through the writer and this reader."""
    originals = {f"/test/{name}": populated(cls, extreme=extreme) for name, cls in planning_message_classes().items()}
    for key in (T.SUPERVISION_MARKERS, T.DIAGNOSTICS, T.CLOCK):
        originals[key.value] = _sample(TOPICS[key].msg_type, extreme=extreme)
    write_bag(tmp_path / "bag", [(topic, None, T0 + i, message) for i, (topic, message) in enumerate(originals.items())])
    with BagReader(tmp_path / "bag") as bag:
        decoded = {m.topic: deserialize(m) for m in bag.messages()}
    assert decoded.keys() == originals.keys()
    different = [topic for topic, message in originals.items() if not same_message(message, decoded[topic])]
    assert not different


def _assert_same_fields(expected, decoded, path):
    """Compare an rclpy message with a rosbags-decoded one field by field (floats by bit pattern)."""
    if hasattr(expected, "get_fields_and_field_types"):
        for name in expected.get_fields_and_field_types():
            _assert_same_fields(getattr(expected, name), getattr(decoded, name), f"{path}.{name}")
    elif isinstance(expected, (list, tuple)) or type(expected).__name__ in ("ndarray", "array"):
        expected, decoded = list(expected), list(decoded)
        assert len(expected) == len(decoded), path
        for i, (e, d) in enumerate(zip(expected, decoded)):
            _assert_same_fields(e, d, f"{path}[{i}]")
    else:
        expected = expected.item() if hasattr(expected, "item") else expected
        decoded = decoded.item() if hasattr(decoded, "item") else decoded
        if isinstance(expected, float):
            assert struct.pack("<d", expected) == struct.pack("<d", float(decoded)), path
        elif isinstance(expected, bytes):  # rclpy spells a `byte` as 1-byte bytes, rosbags as a (signed) int
            assert expected == bytes([decoded & 0xFF]), path
        else:
            assert expected == decoded, path


def test_rosbags_decodes_the_bag_with_only_the_embedded_definitions(tmp_path):
    """An independent reader, given no .msg files, decodes every message from the schemas in the bag."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    originals = {f"/test/{name}": populated(cls) for name, cls in planning_message_classes().items()}
    originals[T.SUPERVISION_MARKERS.value] = _sample("visualization_msgs/msg/MarkerArray")
    originals[T.DIAGNOSTICS.value] = _sample("diagnostic_msgs/msg/DiagnosticArray")
    write_bag(tmp_path / "bag", [(topic, None, T0 + i, message) for i, (topic, message) in enumerate(originals.items())])
    typestore = get_typestore(Stores.EMPTY)  # knows no types at all
    with Reader(tmp_path / "bag") as reader:
        for connection in reader.connections:
            typestore.register(get_types_from_msg(connection.msgdef.data, connection.msgtype))
        decoded = 0
        for connection, _timestamp, data in reader.messages():
            _assert_same_fields(originals[connection.topic], typestore.deserialize_cdr(data, connection.msgtype),
                                connection.topic)
            decoded += 1
    assert decoded == len(originals)


# -- reading ---------------------------------------------------------------------------------------

def test_reader_filters_by_topic_and_time_window(tmp_path):
    _small_bag(tmp_path / "bag")
    with BagReader(tmp_path / "bag") as bag:
        assert (bag.start_ns, bag.end_ns, bag.message_count) == (T0, T0 + 20 * MS, 5)
        assert bag.topics["/env/route"].offered_qos[0].transient_local
        window = [(m.topic, m.log_time_ns - T0) for m in bag.messages(start_ns=T0 + 5 * MS, end_ns=T0 + 15 * MS)]
        assert window == [("/env/route", 5 * MS), ("/env/ego_state", 10 * MS), ("/planning/selected", 15 * MS)]
        assert [m.log_time_ns - T0 for m in bag.messages(topics=["/env/ego_state"])] == [0, 10 * MS, 20 * MS]
        with pytest.raises(BagError, match="no topic /nowhere"):
            bag.messages(topics=["/nowhere"])


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_a_single_mcap_file_is_a_bag_too(tmp_path, compression):
    messages = _small_bag(tmp_path / "bag", compression=compression)
    (tmp_path / "bag" / "metadata.yaml").unlink()
    with BagReader(tmp_path / "bag" / "bag_0.mcap") as bag:
        routes = [deserialize(m) for m in bag.messages(topics=["/env/route"])]
    assert len(routes) == 1 and same_message(routes[0], messages["/env/route"])


def test_a_sqlite3_bag_written_by_rosbags_reads_back(tmp_path):
    from rosbags.rosbag2 import StoragePlugin, Writer

    ego = _sample("planning_msgs/msg/EgoState")
    msg_type = "planning_msgs/msg/EgoState"
    with Writer(tmp_path / "sqlite_bag", version=8, storage_plugin=StoragePlugin.SQLITE3) as writer:
        connection = writer.add_connection("/env/ego_state", msg_type, msgdef=message_definition(msg_type),
                                           rihs01=type_description_hash(msg_type))
        for i in range(3):
            writer.write(connection, T0 + i * MS, serialize_message(ego))
    [db3] = (tmp_path / "sqlite_bag").glob("*.db3")
    for path in (tmp_path / "sqlite_bag", db3):
        with BagReader(path) as bag:
            stored = list(bag.messages())
            assert bag.topics["/env/ego_state"].msg_type == msg_type
        assert [m.log_time_ns - T0 for m in stored] == [0, MS, 2 * MS]
        assert all(same_message(deserialize(m), ego) for m in stored)


def test_write_bag_takes_records_of_objects_and_raw_bytes(tmp_path):
    ego = _sample("planning_msgs/msg/EgoState")
    write_bag(tmp_path / "bag", [("/env/ego_state", None, T0, ego),
                                 ("/env/ego_state", "planning_msgs/msg/EgoState", T0 + MS, serialize_message(ego)),
                                 ("/custom/raw", "planning_msgs/EgoState", T0 + 2 * MS, serialize_message(ego))])
    with BagReader(tmp_path / "bag") as bag:
        assert bag.topics["/custom/raw"].msg_type == "planning_msgs/msg/EgoState"
        assert bag.topics["/custom/raw"].offered_qos == ()  # not in the table and no offer given
        assert all(same_message(deserialize(m), ego) for m in bag.messages())


def test_writer_rejects_what_would_make_a_wrong_bag(tmp_path):
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("x")
    with pytest.raises(BagError, match="exists already"):
        BagWriter(tmp_path / "full")
    ego = _sample("planning_msgs/msg/EgoState")
    with BagWriter(tmp_path / "bag") as writer:
        writer.write("/env/ego_state", ego, T0)
        with pytest.raises(BagError, match="carries planning_msgs/msg/EgoState, not planning_msgs/msg/Route"):
            writer.write("/env/ego_state", _sample("planning_msgs/msg/Route"), T0)
        with pytest.raises(BagError, match="give its msg_type"):
            writer.write("/raw", b"\x00\x01\x00\x00", T0)
        with pytest.raises(BagError, match="log_time_ns must be an integer"):
            writer.write("/env/ego_state", ego, -1)
        with pytest.raises(UnknownMessageType, match="acme_msgs/msg/Widget"):
            writer.add_topic("/widget", "acme_msgs/msg/Widget")
    with pytest.raises(BagError, match="closed"):
        writer.write("/env/ego_state", ego, T0)


@pytest.mark.timeout(20)
def test_a_type_unknown_here_is_readable_but_not_decodable(tmp_path):
    with BagWriter(tmp_path / "bag") as writer:
        writer.add_topic("/widget", "acme_msgs/msg/Widget", definition="int32 size\n")
        writer.write("/widget", struct.pack("<4si", b"\x00\x01\x00\x00", 7), T0)
    with BagReader(tmp_path / "bag") as bag:
        [message] = bag.messages()
        assert bag.topics["/widget"].definition == "int32 size\n"
        with pytest.raises(UnknownMessageType, match="acme_msgs/msg/Widget is not available in this environment"):
            deserialize(message)


# -- damaged input: a clear BagError, quickly --------------------------------------------------------

@pytest.mark.timeout(20)
def test_missing_bags_are_named(tmp_path):
    with pytest.raises(BagError, match=f"bag not found: {tmp_path / 'nothing'}"):
        BagReader(tmp_path / "nothing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(BagError, match="has no metadata.yaml"):
        BagReader(tmp_path / "empty")
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(BagError, match="not a bag file"):
        BagReader(tmp_path / "notes.txt")


@pytest.mark.timeout(20)
@pytest.mark.parametrize("metadata, problem", [
    ("rosbag2_bagfile_information: [unclosed", "not YAML"),
    ("- just\n- a list\n", "no rosbag2_bagfile_information mapping"),
    ("rosbag2_bagfile_information:\n  version: 8\n", "storage_identifier is missing"),
    ("", "no rosbag2_bagfile_information mapping"),
    ("rosbag2_bagfile_information:\n  version: 8\n  storage_identifier: mcap\n  relative_file_paths: [bag_0.mcap]\n"
     "  starting_time: {}\n  duration: {}\n  message_count: 1\n  topics_with_message_count: [{message_count: 1}]\n",
     "topics_with_message_count.0. has no topic name and type"),
], ids=["not-yaml", "a-list", "missing-keys", "empty", "topic-without-name"])
def test_malformed_metadata_is_reported(tmp_path, metadata, problem):
    _small_bag(tmp_path / "bag")
    (tmp_path / "bag" / "metadata.yaml").write_text(metadata)
    with pytest.raises(BagError, match=f"malformed {tmp_path / 'bag' / 'metadata.yaml'}.*{problem}"):
        BagReader(tmp_path / "bag")


@pytest.mark.timeout(20)
@pytest.mark.parametrize("change, problem", [
    (lambda info: info.update(version=10), "bagfile version 10 is not supported"),
    (lambda info: info.update(storage_identifier="hdf5"), "storage 'hdf5' is not supported"),
    (lambda info: info["topics_with_message_count"][0]["topic_metadata"].update(serialization_format="ros1"),
     "only cdr is supported"),
], ids=["version", "storage", "serialization"])
def test_metadata_this_reader_cannot_handle_is_named(tmp_path, change, problem):
    _small_bag(tmp_path / "bag")
    metadata_path = tmp_path / "bag" / "metadata.yaml"
    metadata = yaml.safe_load(metadata_path.read_text())
    change(metadata["rosbag2_bagfile_information"])
    metadata_path.write_text(yaml.safe_dump(metadata))
    with pytest.raises(BagError, match=problem):
        BagReader(tmp_path / "bag")


@pytest.mark.timeout(20)
def test_metadata_naming_a_missing_storage_file_is_reported(tmp_path):
    _small_bag(tmp_path / "bag")
    (tmp_path / "bag" / "bag_0.mcap").unlink()
    with pytest.raises(BagError, match="storage files that are missing: .*bag_0.mcap"):
        BagReader(tmp_path / "bag")


def _read_all(path) -> int:
    with BagReader(path) as bag:
        return sum(1 for _ in bag.messages())


@pytest.mark.timeout(20)
def test_a_truncated_mcap_is_reported_as_truncated(tmp_path):
    _small_bag(tmp_path / "bag")
    mcap_file = tmp_path / "bag" / "bag_0.mcap"
    data = mcap_file.read_bytes()
    mcap_file.write_bytes(data[: len(data) // 2])
    for path in (tmp_path / "bag", mcap_file):
        with pytest.raises(BagError, match=f"truncated MCAP file {mcap_file}"):
            _read_all(path)


@pytest.mark.timeout(20)
@pytest.mark.parametrize("where", [0.5, 0.3, 0.7])
def test_flipped_bytes_in_an_mcap_are_reported_as_corrupt(tmp_path, where):
    _small_bag(tmp_path / "bag")
    mcap_file = tmp_path / "bag" / "bag_0.mcap"
    data = bytearray(mcap_file.read_bytes())
    middle = int(len(data) * where)
    data[middle:middle + 16] = bytes(b ^ 0xFF for b in data[middle:middle + 16])
    mcap_file.write_bytes(bytes(data))
    with pytest.raises(BagError, match=f"corrupt MCAP file {mcap_file}"):
        _read_all(tmp_path / "bag")


def test_an_undamaged_bag_reads_completely(tmp_path):
    """The control for the damage tests above: the same bag, unmodified, reads without error."""
    _small_bag(tmp_path / "bag")
    assert _read_all(tmp_path / "bag") == 5


# -- command line (these argument errors and failures are found before any ROS start-up) ----------

@pytest.mark.parametrize("argv, reason", [
    (["replay", "{bag}", "--rate", "-1"], "--rate"),
    (["replay", "{bag}", "--rate", "nan"], "rate must be >= 0"),
    (["replay", "{bag}", "--remap", "/env/ego_state=/x"], "bad remapping"),
    (["replay", "{bag}", "--start", "2", "--end", "1"], "--end 1 is before --start 2"),
    (["replay", "{bag}", "--start", "60"], "past the end of the bag"),
    (["replay", "{tmp}/nothing"], "does not exist"),
    (["record", "{bag}"], "exists and is not empty"),
    (["record", "{tmp}/new", "--topic", "relative/topic"], "must be absolute"),
    (["record", "{tmp}/new", "--duration", "0"], "--duration"),
    (["bench", "replay", "--duration", "0.5"], "--duration"),
], ids=lambda value: value if isinstance(value, str) else None)
def test_bad_arguments_exit_2_with_one_line(tmp_path, capsys, argv, reason):
    _small_bag(tmp_path / "bag")
    assert main([arg.format(bag=tmp_path / "bag", tmp=tmp_path) for arg in argv]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "error:" in err and reason in err, err


@pytest.mark.timeout(20)
def test_replaying_a_damaged_bag_fails_with_its_reason(tmp_path, capsys):
    _small_bag(tmp_path / "bag")
    mcap_file = tmp_path / "bag" / "bag_0.mcap"
    mcap_file.write_bytes(mcap_file.read_bytes()[:100])
    started = time.monotonic()
    assert main(["replay", str(tmp_path / "bag")]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("hplan: error: truncated MCAP file") and str(mcap_file) in err
    assert time.monotonic() - started < 10

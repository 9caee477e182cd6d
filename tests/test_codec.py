"""The network definition and its codec, against the real acc.dbc and real cantools."""

from __future__ import annotations

import math

import can
import cantools
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dbc import DEFAULT_DBC, Decoded, Integrity, Network, NetworkError, Transmitter
from hilbase.errors import UserError

# name: (frame id, sender, cycle ms, E2EDataID, receivers)
SENSORS = ("ACC_ECU",)
EXPECTED = {
    "VEHICLE_STATE": (0x100, "CHASSIS", 10, 0x10, SENSORS),
    "WHEEL_SPEEDS": (0x101, "CHASSIS", 20, 0x11, SENSORS),
    "DRIVER_INPUTS": (0x120, "HMI", 20, 0x20, SENSORS),
    **{f"RADAR_OBJ_{k + 1}": (0x200 + k, "RADAR", 50, 0x30 + k, SENSORS) for k in range(4)},
    **{f"CAMERA_OBJ_{k + 1}": (0x210 + k, "CAMERA", 40, 0x40 + k, SENSORS) for k in range(2)},
    "ACC_THROTTLE": (0x300, "ACC_ECU", 10, 0x50, ("CHASSIS",)),
    "ACC_BRAKE": (0x301, "ACC_ECU", 10, 0x51, ("CHASSIS",)),
    "ACC_STATUS": (0x302, "ACC_ECU", 20, 0x52, ("HMI", "CHASSIS")),
}


@pytest.fixture(scope="module")
def net() -> Network:
    return Network.load()


NET = Network.load()  # for parametrisation and hypothesis (module fixtures do not reach strategies)
NAMES = NET.names


def settable(name: str) -> list[cantools.database.Signal]:
    return [s for s in NET.message(name).signals if s.name not in ("CRC", "Counter")]


def grid_value(signal: cantools.database.Signal) -> st.SearchStrategy[float]:
    """Physical values in [min, max] that lie on the signal's scale grid."""
    lo = math.ceil((signal.minimum - signal.offset) / signal.scale - 1e-9)
    hi = math.floor((signal.maximum - signal.offset) / signal.scale + 1e-9)
    return st.integers(lo, hi).map(lambda raw: raw * signal.scale + signal.offset)


def flipped(msg: can.Message, byte: int, mask: int) -> can.Message:
    data = bytearray(msg.data)
    data[byte] ^= mask
    return can.Message(arbitration_id=msg.arbitration_id, data=data, is_extended_id=False, dlc=8)


# -- the DBC file ----------------------------------------------------------


def test_dbc_loads_strict_with_the_specified_layout():
    db = cantools.database.load_file(DEFAULT_DBC, strict=True)
    assert {node.name for node in db.nodes} == {"ACC_ECU", "CHASSIS", "HMI", "RADAR", "CAMERA"}
    assert db.dbc.attributes["BusType"].value == "CAN"
    assert {m.name for m in db.messages} == set(EXPECTED)
    for message in db.messages:
        frame_id, sender, cycle_ms, data_id, receivers = EXPECTED[message.name]
        assert (message.frame_id, message.senders, message.cycle_time) == (frame_id, [sender], cycle_ms)
        assert not message.is_extended_frame and message.length == 8
        assert message.comment
        attributes = message.dbc.attributes
        assert attributes["E2EDataID"].value == data_id
        assert attributes["GenMsgSendType"].value == 0  # "Cyclic"
        crc, counter = message.get_signal_by_name("CRC"), message.get_signal_by_name("Counter")
        assert (crc.start, crc.length, crc.is_signed) == (0, 8, False)
        assert (counter.start, counter.length, counter.is_signed, counter.maximum) == (8, 4, False, 15)
        for signal in message.signals:
            assert signal.byte_order == "little_endian", signal.name
            assert signal.comment, signal.name
            assert signal.unit or signal.scale == 1, signal.name  # cantools reads "" (dimensionless) as None
            assert signal.minimum is not None and signal.maximum is not None, signal.name
            assert sorted(signal.receivers) == sorted(receivers), signal.name


def test_every_range_bound_fits_its_bits():
    for name in NAMES:
        for signal in NET.message(name).signals:
            span = 1 << signal.length
            raw_lo, raw_hi = (-span // 2, span // 2 - 1) if signal.is_signed else (0, span - 1)
            for bound in (signal.minimum, signal.maximum):
                assert raw_lo <= round((bound - signal.offset) / signal.scale) <= raw_hi, (name, signal.name)


def test_enums_have_value_tables():
    status = NET.message("ACC_STATUS")
    assert status.get_signal_by_name("Mode").choices[5] == "Fault"
    assert status.get_signal_by_name("FaultReason").choices[3] == "E2ECrc"
    assert status.get_signal_by_name("FaultSource").choices[4] == "Radar"
    camera = NET.message("CAMERA_OBJ_1")
    assert camera.get_signal_by_name("Lane").choices[1] == "Ego"
    assert camera.get_signal_by_name("Class").choices[5] == "Pedestrian"
    assert NET.message("RADAR_OBJ_3").get_signal_by_name("Measured").choices[0] == "Predicted"


# -- Network ---------------------------------------------------------------


def test_network_carries_cycle_times_ids_and_e2e_properties(net):
    assert net.names == tuple(EXPECTED)
    for name, (frame_id, _, cycle_ms, data_id, _) in EXPECTED.items():
        assert net.frame_id(name) == frame_id
        assert net.name_of(frame_id) == name
        assert net.cycle_time_s(name) == pytest.approx(cycle_ms / 1000)
        e2e = net.message(name).autosar.e2e
        assert (e2e.category, e2e.payload_length) == ("Profile2", 8)
        assert e2e.data_ids == [(data_id + k) % 256 for k in range(16)]
    assert net.name_of(0x7FF) is None


def test_unknown_message_names_the_known_ones(net):
    with pytest.raises(NetworkError) as error:
        net.message("RADAR_OBJ_9")
    assert "'RADAR_OBJ_9'" in str(error.value) and str(DEFAULT_DBC) in str(error.value)
    assert "RADAR_OBJ_1" in str(error.value)
    with pytest.raises(NetworkError):
        net.cycle_time_s("nope")
    assert issubclass(NetworkError, UserError)


def _dbc_with(tmp_path, old: str, new: str, count: int = 1):
    text = DEFAULT_DBC.read_text()
    assert old in text
    path = tmp_path / "broken.dbc"
    path.write_text(text.replace(old, new, count))
    return path


@pytest.mark.parametrize(
    ("old", "new", "reason"),
    [
        ("BU_: ACC_ECU", "BU_: ACC_ECU }}} garbage", "Invalid syntax"),
        ('BA_ "GenMsgCycleTime" BO_ 513 50;\n', "", "GenMsgCycleTime"),
        ('BA_ "E2EDataID" BO_ 769 81;\n', "", "E2EDataID"),
        ("SG_ Standstill : 12|1@1+", "SG_ Standstill : 16|1@1+", "overlapping"),
        (' SG_ CRC : 0|8@1+ (1,0) [0|255] "" ACC_ECU\n', "", "CRC"),
        ("SG_ Counter : 8|4@1+", "SG_ Counter : 8|3@1+", "Counter"),
        ('[0|100] "m/s"', '[0|1000] "m/s"', "EgoSpeed"),
    ],
    ids=["syntax", "no-cycle-time", "no-data-id", "overlap", "no-crc", "short-counter", "unrepresentable"],
)
def test_broken_dbc_is_one_line_network_error(tmp_path, old, new, reason):
    path = _dbc_with(tmp_path, old, new)
    with pytest.raises(NetworkError) as error:
        Network.load(path)
    text = str(error.value)
    assert text.startswith(f"{path}: ") and reason in text
    assert "\n" not in text


@pytest.mark.parametrize("content", [None, "", "BO_ garbage\n\x00\x01", b"\xff\xfe\x00"], ids=repr)
def test_unreadable_dbc_is_one_line_network_error(tmp_path, content):
    path = tmp_path / "bad.dbc"
    if isinstance(content, bytes):
        path.write_bytes(content)
    elif content is not None:
        path.write_text(content)
    with pytest.raises(NetworkError) as error:
        Network.load(path)
    text = str(error.value)
    assert text.startswith(f"{path}: ") and text.isprintable()


# -- encode / decode round trip --------------------------------------------


@pytest.mark.parametrize("name", NAMES)
@settings(max_examples=50, deadline=None)
@given(data=st.data())
def test_round_trip_every_message(name, data):
    values = {s.name: data.draw(grid_value(s), label=s.name) for s in settable(name)}
    decoded = NET.decode(NET.transmitter().encode(name, values))
    assert decoded.ok and decoded.integrity is Integrity.OK and decoded.name == name
    assert decoded.signals.keys() == values.keys()
    for signal in settable(name):
        assert decoded.signals[signal.name] == pytest.approx(values[signal.name], abs=signal.scale / 2)


def test_range_bounds_round_trip(net):
    tx = net.transmitter()
    for name in NAMES:
        for pick in ("minimum", "maximum"):
            values = {s.name: getattr(s, pick) for s in settable(name)}
            decoded = net.decode(tx.encode(name, values))
            assert decoded.ok
            for signal in settable(name):
                assert decoded.signals[signal.name] == pytest.approx(values[signal.name], abs=signal.scale / 2)


def test_encoded_frame_is_standard_8_byte_with_timestamp(net):
    msg = net.transmitter().encode("ACC_BRAKE", {"BrakeActive": 1, "BrakePressure": 12.5}, timestamp=3.25)
    assert (msg.arbitration_id, msg.is_extended_id, msg.dlc, len(msg.data), msg.timestamp) == (
        0x301, False, 8, 8, 3.25,
    )
    assert cantools.autosar.check_profile2_crc(msg.data, net.message("ACC_BRAKE"))


def test_missing_signals_default_to_zero_or_the_minimum(net):
    decoded = net.decode(net.transmitter().encode("DRIVER_INPUTS", {"MainSwitch": 1}))
    assert decoded.signals["MainSwitch"] == 1
    assert decoded.signals["SetSpeedRequest"] == 0
    assert decoded.signals["TimeGapSetting"] == pytest.approx(0.8)  # 0 s is outside [0.8, 3]


@pytest.mark.parametrize(
    ("name", "signal", "value", "clamped"),
    [
        ("VEHICLE_STATE", "EgoSpeed", 250.0, 100.0),
        ("VEHICLE_STATE", "EgoSpeed", -3.0, 0.0),
        ("VEHICLE_STATE", "LongAccel", -1e9, -20.0),
        ("VEHICLE_STATE", "LongAccel", math.inf, 20.0),
        ("DRIVER_INPUTS", "TimeGapSetting", 0.1, 0.8),
        ("RADAR_OBJ_2", "LateralOffset", 30.0, 20.0),
        ("CAMERA_OBJ_1", "Class", 7, 5),
        ("ACC_STATUS", "AccelRequest", -35.0, -10.0),
        ("ACC_STATUS", "DesiredGap", 500.0, 200.0),
    ],
)
def test_out_of_range_values_are_clamped(net, name, signal, value, clamped):
    decoded = net.decode(net.transmitter().encode(name, {signal: value}))
    assert decoded.ok
    assert decoded.signals[signal] == pytest.approx(clamped)


def test_nan_is_refused(net):
    with pytest.raises(ValueError, match="EgoSpeed"):
        net.transmitter().encode("VEHICLE_STATE", {"EgoSpeed": math.nan})


def test_unknown_and_e2e_signals_are_refused(net):
    tx = net.transmitter()
    with pytest.raises(NetworkError, match="'Speed'.*EgoSpeed"):
        tx.encode("VEHICLE_STATE", {"Speed": 1.0})
    for owned in ("CRC", "Counter"):
        with pytest.raises(NetworkError, match=owned):
            tx.encode("VEHICLE_STATE", {owned: 3})
    with pytest.raises(NetworkError, match="unknown message"):
        tx.encode("VEHICLE", {})


def test_transmitter_of_a_node_sends_only_its_messages(net):
    ecu = net.transmitter(node="ACC_ECU")
    with pytest.raises(NetworkError, match="RADAR_OBJ_1.*RADAR"):
        ecu.encode("RADAR_OBJ_1", {"Range": 10.0})
    for name in ("ACC_THROTTLE", "ACC_BRAKE", "ACC_STATUS"):
        assert net.decode(ecu.encode(name, {})).ok
    with pytest.raises(NetworkError, match="unknown node 'ECU'"):
        net.transmitter(node="ECU")
    assert isinstance(ecu, Transmitter)


# -- E2E: CRC --------------------------------------------------------------


@settings(max_examples=200, deadline=None)
@given(
    name=st.sampled_from(NAMES),
    frames_before=st.integers(0, 15),
    byte=st.integers(1, 7),
    bit=st.integers(0, 7),
)
def test_any_flipped_payload_bit_is_a_crc_error(name, frames_before, byte, bit):
    tx = NET.transmitter()
    for _ in range(frames_before):  # vary the counter, hence the data ID
        tx.encode(name, {})
    decoded = NET.decode(flipped(tx.encode(name, {}), byte, 1 << bit))
    assert decoded.integrity is Integrity.CRC_ERROR and not decoded.ok


def test_every_wrong_crc_byte_is_a_crc_error(net):
    msg = net.transmitter().encode("ACC_STATUS", {"Mode": 2, "SetSpeed": 25.0})
    for mask in range(1, 256):
        assert net.decode(flipped(msg, 0, mask)).integrity is Integrity.CRC_ERROR
    assert net.decode(msg).ok


def test_frame_under_another_id_is_a_crc_error(net):
    """The per-message data IDs catch a payload masquerading as another message."""
    msg = net.transmitter().encode("RADAR_OBJ_1", {"Range": 40.0, "Valid": 1})
    masquerade = can.Message(arbitration_id=net.frame_id("RADAR_OBJ_2"), data=msg.data, is_extended_id=False)
    assert net.decode(masquerade).integrity is Integrity.CRC_ERROR


def test_short_frame_is_a_crc_error(net):
    msg = can.Message(arbitration_id=0x100, data=b"\x00\x01\x02", is_extended_id=False)
    decoded = net.decode(msg)
    assert decoded.integrity is Integrity.CRC_ERROR and decoded.signals == {}


# -- values outside the DBC: intact frames a receiver must not use ------------


def _raw_beyond(signal) -> int | None:
    """A raw value that decodes outside [minimum, maximum], if the signal's bits can carry one."""
    lo_raw = -(1 << (signal.length - 1)) if signal.is_signed else 0
    hi_raw = (1 << (signal.length - 1)) - 1 if signal.is_signed else (1 << signal.length) - 1
    for raw in (hi_raw, lo_raw):
        phys = raw * signal.scale + signal.offset
        if phys > signal.maximum + signal.scale or phys < signal.minimum - signal.scale:
            return raw
    return None


BEYOND = [(m.name, s.name) for m in NET.db.messages for s in m.signals
          if s.name not in ("CRC", "Counter") and _raw_beyond(s) is not None]


@pytest.mark.parametrize(("name", "signal"), BEYOND)
def test_a_raw_value_beyond_the_dbc_range_with_a_good_crc_is_out_of_range(net, name, signal):
    message = net.message(name)
    sig = message.get_signal_by_name(signal)
    good = net.transmitter().encode(name, {})
    raw = message.decode(good.data, decode_choices=False, scaling=False)
    raw[signal] = _raw_beyond(sig)
    data = bytearray(message.encode(raw, scaling=False, strict=False))
    data[0] = net.crc(bytes(data[1:]), name)
    decoded = net.decode(can.Message(arbitration_id=good.arbitration_id, data=data, is_extended_id=False))
    assert decoded.integrity is Integrity.OUT_OF_RANGE and not decoded.ok


def test_most_signals_can_carry_values_beyond_their_range():
    assert len(BEYOND) > 30  # the check above is not vacuous


def test_foreign_frames_are_ignored(net):
    assert net.decode(can.Message(arbitration_id=0x7E0, data=bytes(8), is_extended_id=False)) is None
    good = net.transmitter().encode("ACC_STATUS", {})
    extended = can.Message(arbitration_id=good.arbitration_id, data=good.data, is_extended_id=True)
    assert net.decode(extended) is None


def test_decoded_is_immutable(net):
    decoded = net.decode(net.transmitter().encode("ACC_BRAKE", {}))
    assert isinstance(decoded, Decoded)
    with pytest.raises(AttributeError):
        decoded.integrity = Integrity.CRC_ERROR  # type: ignore[misc]

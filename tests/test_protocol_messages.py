"""Messages: the declarative table, round trips of every message, malformed payloads, bad values."""

from __future__ import annotations

import dataclasses
import math
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from idmbench.protocol import (
    MAX_DATA_SAMPLES,
    MAX_PAYLOAD,
    MAX_PLANAR_SAMPLES,
    MAX_STRING_BYTES,
    MAX_TABLE_CHUNK,
    MESSAGE_SPECS,
    Ack,
    ChannelWave,
    ClearFault,
    Configure,
    ConfigureCamera,
    ConfigurePlanar,
    Data,
    DataPlanar,
    DeviceState,
    ErrorCode,
    FaultCode,
    GetStatus,
    Hello,
    HelloReply,
    LocalProtocolError,
    MalformedMessage,
    Nak,
    Read,
    ReadPlanar,
    RemoteProtocolError,
    ReplyMessage,
    RequestMessage,
    Reset,
    Setup,
    Stage,
    Start,
    Status,
    Stop,
    UnknownMessage,
    UploadChannelTable,
    UploadTable,
    Wave,
    ConfigureMove,
    GetMoveStatus,
    MoveFail,
    MoveState,
    MoveStatus,
    UploadStepMap,
    SetStepShape,
    UploadPlanarStepMap,
    ConfigurePlanarMove,
    GetPlanarMoveStatus,
    PlanarMoveStatus,
    clip_utf8,
    decode_message,
    encode_message,
    expected_reply,
    is_known_type,
    is_request_type,
    message_type,
)

# ---------------------------------------------------------------------------------------------
# strategies, one per message type

u8 = st.integers(0, 0xFF)
u16 = st.integers(0, 0xFFFF)
u32 = st.integers(0, 0xFFFF_FFFF)
u64 = st.integers(0, 0xFFFF_FFFF_FFFF_FFFF)
f64 = st.floats(allow_nan=False, allow_infinity=False)
str8 = st.text(max_size=80).filter(lambda s: len(s.encode("utf-8")) <= MAX_STRING_BYTES)


@st.composite
def data_msgs(draw):
    n = draw(st.integers(0, MAX_DATA_SAMPLES))
    if draw(st.booleans()):  # mostly short, sometimes up to the limit
        n = min(n, 40)
    words = draw(st.lists(u32, min_size=n, max_size=n))
    codes = draw(st.binary(min_size=n, max_size=n))
    return Data(draw(u64), tuple(words), codes)


@st.composite
def data_planar_msgs(draw):
    n = draw(st.integers(0, MAX_PLANAR_SAMPLES))
    if draw(st.booleans()):
        n = min(n, 20)
    words = draw(st.lists(u32, min_size=3 * n, max_size=3 * n))
    codes = draw(st.binary(min_size=3 * n, max_size=3 * n))
    return DataPlanar(draw(u64), tuple(words), codes)


def _channel_kw(ch):
    return {f"wave{ch}": st.sampled_from(ChannelWave), f"amp{ch}_v": f64, f"freq{ch}_hz": f64, f"duty{ch}": f64,
            f"phase{ch}": f64}


MESSAGE_STRATEGIES = {
    Hello: st.just(Hello()),
    Configure: st.builds(
        Configure,
        wave=st.sampled_from(Wave),
        amp_v=f64,
        freq_hz=f64,
        duty=f64,
        cycles=u32,
        hold_ticks=u32,
        setup=st.sampled_from(Setup),
    ),
    UploadTable: st.builds(UploadTable, offset=u32, codes=st.binary(max_size=MAX_TABLE_CHUNK)),
    Start: st.just(Start()),
    Stop: st.just(Stop()),
    GetStatus: st.just(GetStatus()),
    ClearFault: st.just(ClearFault()),
    Reset: st.just(Reset()),
    Read: st.builds(Read, start=u64, max_count=u32),
    ConfigurePlanar: st.builds(ConfigurePlanar, cycles=u32, hold_ticks=u32, align_edges=u8,
                               **_channel_kw(1), **_channel_kw(2), **_channel_kw(3)),
    UploadChannelTable: st.builds(UploadChannelTable, channel=u8, offset=u32, codes=st.binary(max_size=MAX_TABLE_CHUNK - 1)),
    ReadPlanar: st.builds(ReadPlanar, start=u64, max_count=u32),
    ConfigureCamera: st.builds(ConfigureCamera, every_ticks=u32, exposure_ticks=u32, max_frames=u32),
    HelloReply: st.builds(
        HelloReply,
        protocol_version=u8,
        device_name=str8,
        firmware_version=str8,
        fs_hz=u32,
        optics_n=u16,
        buffer_capacity=u32,
        max_amp_v=f64,
        max_freq_hz=f64,
        table_capacity=u32,
        stage=st.sampled_from(Stage),
        axes=u8,
        channels=u8,
    ),
    Ack: st.just(Ack()),
    Nak: st.builds(Nak, error=st.sampled_from(ErrorCode), detail=str8),
    Status: st.builds(
        Status,
        state=st.sampled_from(DeviceState),
        tick=u64,
        total_ticks=u64,
        samples_stored=u64,
        oldest_sample=u64,
        fault=st.sampled_from(FaultCode),
        fault_tick=u64,
    ),
    Data: data_msgs(),
    DataPlanar: data_planar_msgs(),
}

# closed-loop positioning (0x10-0x17 / 0x90-0x97)
_f64s = st.lists(f64, max_size=12).map(tuple)
MESSAGE_STRATEGIES.update({
    UploadStepMap: st.builds(UploadStepMap, freq_hz=f64, settle_ticks=u16, average_ticks=u16, amp_v=_f64s,
                             forward_m=_f64s, backward_m=_f64s),
    SetStepShape: st.builds(SetStepShape, shaper_half_ticks=u16, forward_m=_f64s, backward_m=_f64s),
    ConfigureMove: st.builds(ConfigureMove, target_counts=f64, tol_counts=f64, dwell_ticks=u32, timeout_ticks=u32,
                             hold_ticks=u32, max_amp_v=f64, freq_hz=f64),
    GetMoveStatus: st.just(GetMoveStatus()),
    MoveStatus: st.builds(MoveStatus, state=st.sampled_from(MoveState), reason=st.sampled_from(MoveFail), state_tick=u64,
                          tick=u64, steps=u32, last_error_counts=f64, settled=u8, settled_tick=u64,
                          max_hold_error_counts=f64),
    UploadPlanarStepMap: st.builds(UploadPlanarStepMap, freq_hz=f64, settle_ticks=u16, average_ticks=u16,
                                   coarse_cycles=u16, coarse_amp_v=f64, amp_v=_f64s, coarse=_f64s, single=_f64s),
    ConfigurePlanarMove: st.builds(ConfigurePlanarMove, target_x_m=f64, target_y_m=f64, target_theta_rad=f64, tol_m=f64,
                                   tol_rad=f64, dwell_ticks=u32, timeout_ticks=u32, hold_ticks=u32, max_amp_v=f64,
                                   freq_hz=f64),
    GetPlanarMoveStatus: st.just(GetPlanarMoveStatus()),
    PlanarMoveStatus: st.builds(PlanarMoveStatus, state=st.sampled_from(MoveState), reason=st.sampled_from(MoveFail),
                                state_tick=u64, tick=u64, steps=u32, error_x_m=f64, error_y_m=f64, error_theta_rad=f64,
                                settled=u8, settled_tick=u64, max_hold_error_m=f64, max_hold_error_rad=f64),
})

any_message = st.one_of(*MESSAGE_STRATEGIES.values())


def test_every_table_entry_has_a_strategy() -> None:
    assert set(MESSAGE_STRATEGIES) == {spec.cls for spec in MESSAGE_SPECS}


# ---------------------------------------------------------------------------------------------
# the table


def test_type_bytes_and_directions() -> None:
    expected = {
        Hello: 0x01,
        Configure: 0x02,
        UploadTable: 0x03,
        Start: 0x04,
        Stop: 0x05,
        GetStatus: 0x06,
        ClearFault: 0x07,
        Reset: 0x08,
        Read: 0x09,
        HelloReply: 0x81,
        Ack: 0x82,
        Nak: 0x83,
        Status: 0x84,
        Data: 0x85,
        ConfigurePlanar: 0x0A,
        UploadChannelTable: 0x0B,
        ReadPlanar: 0x0C,
        ConfigureCamera: 0x0D,
        DataPlanar: 0x86,
    }
    expected.update({UploadStepMap: 0x10, ConfigureMove: 0x11, GetMoveStatus: 0x12, MoveStatus: 0x90,
                     SetStepShape: 0x16})  # closed loop
    expected.update({UploadPlanarStepMap: 0x13, ConfigurePlanarMove: 0x14, GetPlanarMoveStatus: 0x15,
                     PlanarMoveStatus: 0x91})  # planar closed loop
    assert {spec.cls: spec.type_byte for spec in MESSAGE_SPECS} == expected
    for cls, t in expected.items():
        assert message_type(cls) == t and is_known_type(t)
        assert is_request_type(t) == issubclass(cls, RequestMessage)
        assert is_request_type(t) != issubclass(cls, ReplyMessage)
    assert not is_known_type(0x00) and not is_known_type(0x7F) and not is_known_type(0xFF)


def test_expected_replies() -> None:
    assert expected_reply(Hello()) is HelloReply
    assert expected_reply(GetStatus) is Status
    assert expected_reply(Read(0, 1)) is Data
    for cls in (Configure, UploadTable, Start, Stop, ClearFault, Reset):
        assert expected_reply(cls) is Ack
    with pytest.raises(LocalProtocolError):
        expected_reply(Ack)


def test_enum_values() -> None:
    assert {e.name: e.value for e in ErrorCode} == {
        "UNKNOWN_MESSAGE": 1,
        "BAD_PARAMETER": 2,
        "BAD_STATE": 3,
        "FAULT_ACTIVE": 4,
        "OUT_OF_RANGE": 5,
        "NOT_CONFIGURED": 6,
        "TABLE_TOO_LONG": 7,
        "BUSY": 8,
        "MALFORMED": 9,
    }
    assert [(w.name, w.value) for w in Wave] == [
        ("SAWTOOTH", 1),
        ("TRIANGLE", 2),
        ("SINE", 3),
        ("SQUARE", 4),
        ("HOLD", 5),
        ("TABLE", 6),
    ]
    assert [(s.name, s.value) for s in Setup] == [("IDM", 1), ("PIEZO", 2)]
    assert [(s.name, s.value) for s in DeviceState] == [
        ("IDLE", 0),
        ("CONFIGURED", 1),
        ("RUNNING", 2),
        ("DONE", 3),
        ("FAULT", 4),
    ]
    assert [(f.name, f.value) for f in FaultCode] == [
        ("NONE", 0),
        ("LASER_INVALID", 1),
        ("OVERRUN", 2),
        ("HOST_LOST", 3),
        ("ABORTED", 4),
    ]


FIXED_SIZES = {
    Hello(): 0,
    Start(): 0,
    Stop(): 0,
    GetStatus(): 0,
    ClearFault(): 0,
    Reset(): 0,
    Ack(): 0,
    Read(0, 0): 12,
    Configure(Wave.SINE, 1.0, 1.0, 0.5, 1, 0, Setup.IDM): 34,
    Status(DeviceState.IDLE, 0, 0, 0, 0, FaultCode.NONE, 0): 42,
    UploadTable(0, b""): 6,
    Nak(ErrorCode.BUSY, ""): 2,
    HelloReply(1, "", "", 20000, 128, 0, 100.0, 1000.0, 0): 36,
    Data(0, (), b""): 10,
    ConfigurePlanar(1, 0, 1, *([ChannelWave.SAWTOOTH, 1.0, 1.0, 0.5, 0.0] * 3)): 9 + 3 * 33,
    UploadChannelTable(1, 0, b""): 7,
    ReadPlanar(0, 0): 12,
    ConfigureCamera(2000, 200, 0): 12,
    DataPlanar(0, (), b""): 10,
}


@pytest.mark.parametrize("msg,size", FIXED_SIZES.items(), ids=lambda v: type(v).__name__ if not isinstance(v, int) else str(v))
def test_payload_sizes_match_the_doc(msg, size) -> None:
    assert len(encode_message(msg)[1]) == size


def test_largest_messages_fit_the_payload_limit() -> None:
    big_data = Data(2**64 - 1, (2**32 - 1,) * MAX_DATA_SAMPLES, b"\xff" * MAX_DATA_SAMPLES)
    assert len(encode_message(big_data)[1]) == 10 + 5 * MAX_DATA_SAMPLES == 8010 <= MAX_PAYLOAD
    big_table = UploadTable(0, bytes(MAX_TABLE_CHUNK))
    assert len(encode_message(big_table)[1]) == MAX_PAYLOAD
    s = "x" * MAX_STRING_BYTES
    assert len(encode_message(HelloReply(1, s, s, 1, 1, 1, 1.0, 1.0, 1))[1]) == 36 + 2 * MAX_STRING_BYTES
    big_planar = DataPlanar(2**64 - 1, (2**32 - 1,) * (3 * MAX_PLANAR_SAMPLES), b"\xff" * (3 * MAX_PLANAR_SAMPLES))
    assert len(encode_message(big_planar)[1]) == 10 + 15 * MAX_PLANAR_SAMPLES <= MAX_PAYLOAD
    assert len(encode_message(UploadChannelTable(3, 0, bytes(MAX_TABLE_CHUNK - 1)))[1]) == MAX_PAYLOAD


def test_planar_layout_bytes_and_refusals() -> None:
    d = DataPlanar(5, (1, 2, 3, 4, 5, 6), b"\x01\x02\x03\x04\x05\x06")
    assert encode_message(d)[1] == struct.pack("<QH6I", 5, 2, 1, 2, 3, 4, 5, 6) + bytes(range(1, 7))
    assert decode_message(0x86, encode_message(d)[1]) == d
    with pytest.raises(LocalProtocolError, match="multiple of 3"):
        encode_message(DataPlanar(0, (1, 2), b"\x00\x00"))
    msg = ConfigurePlanar(40, 100, 1, ChannelWave.OFF, 0.0, 300.0, 0.5, 0.0, ChannelWave.SAWTOOTH, 100.0, 300.0, 0.95,
                          0.25, ChannelWave.SAWTOOTH, 100.0, 300.0, 0.05, 0.0)
    assert encode_message(msg)[1][:9] == struct.pack("<IIB", 40, 100, 1)
    assert encode_message(msg)[1][9 + 33 : 9 + 66] == struct.pack("<Bdddd", 1, 100.0, 300.0, 0.95, 0.25)


def test_configure_layout_bytes() -> None:
    msg = Configure(Wave.SAWTOOTH, 80.0, 500.0, 0.9, 10, 200, Setup.PIEZO)
    t, p = encode_message(msg)
    assert t == 0x02
    assert p == struct.pack("<BdddIIB", 1, 80.0, 500.0, 0.9, 10, 200, 2)


def test_status_and_data_layout_bytes() -> None:
    st_msg = Status(DeviceState.RUNNING, 1000, 20000, 1000, 200, FaultCode.NONE, 0)
    assert encode_message(st_msg)[1] == struct.pack("<BQQQQBQ", 2, 1000, 20000, 1000, 200, 0, 0)
    d = Data(7, (1, 0xDEADBEEF), b"\x10\x20")
    assert encode_message(d)[1] == struct.pack("<QH2I", 7, 2, 1, 0xDEADBEEF) + b"\x10\x20"
    h = HelloReply(1, "sim", "0.1", 20000, 128, 4096, 100.0, 2000.0, 65536)
    assert encode_message(h)[1] == (
        b"\x01" + b"\x03sim" + b"\x030.1" + struct.pack("<IHIddIBBB", 20000, 128, 4096, 100.0, 2000.0, 65536, 1, 1, 1)
    )


# ---------------------------------------------------------------------------------------------
# round trips


@given(any_message)
@settings(max_examples=400, deadline=None)
def test_every_message_round_trips(msg) -> None:
    t, payload = encode_message(msg)
    assert len(payload) <= MAX_PAYLOAD
    back = decode_message(t, payload)
    assert type(back) is type(msg)
    assert back == msg
    assert encode_message(back) == (t, payload)  # bit-identical (floats included)


@pytest.mark.parametrize("cls", list(MESSAGE_STRATEGIES), ids=lambda c: c.__name__)
def test_each_type_round_trips(cls) -> None:
    @given(MESSAGE_STRATEGIES[cls])
    @settings(max_examples=25, deadline=None)
    def check(msg):
        assert decode_message(*encode_message(msg)) == msg

    check()


def test_decoded_enums_are_enum_members() -> None:
    back = decode_message(*encode_message(Configure(3, 1.0, 2.0, 0.5, 1, 0, 1)))
    assert back.wave is Wave.SINE and back.setup is Setup.IDM
    nak = decode_message(*encode_message(Nak(ErrorCode.BUSY, "running")))
    assert nak.error is ErrorCode.BUSY and nak.detail == "running"


def test_negative_zero_and_subnormals_are_bit_identical() -> None:
    for v in (-0.0, 5e-324, 1.7976931348623157e308, 0.1):
        msg = Configure(Wave.SINE, v, v, v, 0, 0, Setup.IDM)
        back = decode_message(*encode_message(msg))
        assert struct.pack("<d", back.amp_v) == struct.pack("<d", v)


def test_sequences_are_coerced() -> None:
    d = Data(0, [1, 2, 3], bytearray(b"\x01\x02\x03"))
    assert d.words == (1, 2, 3) and d.codes == b"\x01\x02\x03"
    assert d == Data(0, (1, 2, 3), b"\x01\x02\x03")
    assert UploadTable(0, [1, 2]).codes == b"\x01\x02"
    assert UploadTable(0, memoryview(b"ab")).codes == b"ab"


def test_numpy_arrays_are_accepted() -> None:
    np = pytest.importorskip("numpy")
    d = Data(0, np.arange(5, dtype=np.uint32), np.arange(5, dtype=np.uint8))
    assert d.words == (0, 1, 2, 3, 4) and d.codes == bytes(range(5))
    assert decode_message(*encode_message(d)) == d
    c = Configure(Wave(np.uint8(2)), np.float64(1.5), 2.0, 0.5, np.int64(3), 0, Setup.IDM)
    assert decode_message(*encode_message(c)) == c


def test_every_array_field_of_every_message_is_coerced() -> None:
    """Each ``tuple[...]`` field keeps a tuple and each ``bytes`` field bytes, whatever they were built from."""
    np = pytest.importorskip("numpy")
    from idmbench.protocol import UploadChannelTable, UploadPlanarStepMap, UploadStepMap, SetStepShape, DataPlanar

    amps = np.array([10.0, 50.0, 100.0])
    msgs = [
        UploadStepMap(500.0, 40, 32, amps, [1e-9, 5e-9, 1e-8], np.array([-1e-9, -5e-9, -1e-8])),
        SetStepShape(10, [1e-9, 5e-9, 1e-8], np.array([-1e-9, -5e-9, -1e-8])),
        UploadPlanarStepMap(500.0, 40, 32, 10, 100.0, amps, np.zeros(24), list(np.zeros(72))),
        UploadChannelTable(2, 0, bytearray(b"\x01\x02")),
        DataPlanar(0, np.arange(6, dtype=np.uint32), np.arange(6, dtype=np.uint8)),
    ]
    checked = 0
    for msg in msgs:
        for f in dataclasses.fields(msg):
            v = getattr(msg, f.name)
            if f.type.startswith("tuple["):
                assert type(v) is tuple, (msg, f.name)
                checked += 1
            elif f.type == "bytes":
                assert type(v) is bytes, (msg, f.name)
                checked += 1
        assert decode_message(*encode_message(msg)) == msg and hash(msg) == hash(decode_message(*encode_message(msg)))
    assert checked == 11


# ---------------------------------------------------------------------------------------------
# malformed payloads -> RemoteProtocolError


def valid_examples():
    return [
        Hello(),
        Configure(Wave.SINE, 1.0, 2.0, 0.5, 3, 4, Setup.IDM),
        UploadTable(10, b"\x01\x02\x03"),
        Read(5, 100),
        HelloReply(1, "dev", "1.0", 20000, 128, 100000, 100.0, 2000.0, 4096),
        Ack(),
        Nak(ErrorCode.BAD_PARAMETER, "duty 1.2 outside (0, 1)"),
        Status(DeviceState.DONE, 1, 2, 3, 4, FaultCode.ABORTED, 5),
        Data(100, (1, 2), b"\x03\x04"),
    ]


@pytest.mark.parametrize("msg", valid_examples(), ids=lambda m: type(m).__name__)
def test_wrong_length_is_remote_error(msg) -> None:
    t, p = encode_message(msg)
    with pytest.raises(RemoteProtocolError):
        decode_message(t, p + b"\x00")
    for cut in range(len(p)):
        with pytest.raises(RemoteProtocolError):
            decode_message(t, p[:cut])


@given(any_message, st.data())
@settings(max_examples=200, deadline=None)
def test_random_payload_damage_raises_only_remote_errors(msg, data) -> None:
    t, p = encode_message(msg)
    p = bytearray(p)
    if p:
        i = data.draw(st.integers(0, len(p) - 1))
        p[i] = data.draw(u8)
    if data.draw(st.booleans()):
        p += data.draw(st.binary(max_size=4))
    try:
        back = decode_message(t, bytes(p))
    except RemoteProtocolError:
        return
    # it decoded: it must re-encode to exactly the damaged payload (no silent normalisation)
    assert encode_message(back) == (t, bytes(p))


@given(st.integers(0, 255), st.binary(max_size=64))
@settings(max_examples=300, deadline=None)
def test_arbitrary_payloads_never_raise_anything_else(t, payload) -> None:
    try:
        decode_message(t, payload)
    except RemoteProtocolError:
        pass


def test_unknown_type_is_remote_error() -> None:
    for t in (0x00, 0x0A, 0x7F, 0x80, 0x86, 0xFF):
        with pytest.raises(RemoteProtocolError):
            decode_message(t, b"")


@pytest.mark.parametrize(
    "t,payload",
    [
        (0x02, struct.pack("<BdddIIB", 0, 1.0, 1.0, 0.5, 1, 0, 1)),  # wave 0
        (0x02, struct.pack("<BdddIIB", 7, 1.0, 1.0, 0.5, 1, 0, 1)),  # wave 7
        (0x02, struct.pack("<BdddIIB", 1, 1.0, 1.0, 0.5, 1, 0, 3)),  # setup 3
        (0x02, struct.pack("<BdddIIB", 1, math.nan, 1.0, 0.5, 1, 0, 1)),  # NaN
        (0x02, struct.pack("<BdddIIB", 1, 1.0, math.inf, 0.5, 1, 0, 1)),  # inf
        (0x83, b"\x00\x00"),  # error code 0
        (0x83, b"\x0a\x00"),  # error code 10
        (0x83, b"\x02\x02\xc3\x28"),  # bad UTF-8
        (0x83, b"\x02\x05abc"),  # string length past the end
        (0x84, struct.pack("<BQQQQBQ", 5, 0, 0, 0, 0, 0, 0)),  # state 5
        (0x84, struct.pack("<BQQQQBQ", 0, 0, 0, 0, 0, 5, 0)),  # fault 5
        (0x81, b"\x01\x02\xff\xfe\x00" + struct.pack("<IHIddI", 1, 1, 1, 1.0, 1.0, 1)),  # bad UTF-8
        (0x85, struct.pack("<QH", 0, 3) + bytes(14)),  # 3 samples need 15 bytes
        (0x85, struct.pack("<QH", 0, MAX_DATA_SAMPLES + 1) + bytes(5 * (MAX_DATA_SAMPLES + 1))),
        (0x03, struct.pack("<IH", 0, 4) + b"abc"),  # codes shorter than their count
        (0x03, struct.pack("<IH", 0, 2) + b"abc"),  # trailing byte
        (0x09, struct.pack("<Q", 0)),  # Read without max_count
        (0x01, b"\x00"),  # Hello with a payload
    ],
)
def test_malformed_payloads(t, payload) -> None:
    with pytest.raises(RemoteProtocolError):
        decode_message(t, payload)


# ---------------------------------------------------------------------------------------------
# unencodable values -> LocalProtocolError


def cfg(**kw):
    base = dict(wave=Wave.SINE, amp_v=1.0, freq_hz=10.0, duty=0.5, cycles=1, hold_ticks=0, setup=Setup.IDM)
    base.update(kw)
    return Configure(**base)


@pytest.mark.parametrize(
    "msg",
    [
        cfg(cycles=-1),
        cfg(cycles=2**32),
        cfg(hold_ticks=-5),
        cfg(cycles=1.5),
        cfg(cycles=True),
        cfg(amp_v=math.nan),
        cfg(freq_hz=math.inf),
        cfg(duty=-math.inf),
        cfg(duty="0.5"),
        cfg(amp_v=None),
        cfg(wave=0),
        cfg(wave=7),
        cfg(setup=9),
        cfg(setup="IDM"),
        Read(-1, 10),
        Read(0, 2**32),
        Read(2**64, 1),
        UploadTable(-1, b""),
        UploadTable(0, bytes(MAX_TABLE_CHUNK + 1)),
        UploadTable(0, "abc"),
        Nak(ErrorCode.BUSY, "x" * 256),
        Nak(ErrorCode.BUSY, "é" * 128),  # 256 UTF-8 bytes
        Nak(ErrorCode.BUSY, "\ud800"),  # lone surrogate
        Nak(ErrorCode.BUSY, None),
        Nak(0, "no such code"),
        HelloReply(256, "", "", 1, 1, 1, 1.0, 1.0, 1),
        HelloReply(1, "", "", 1, 70000, 1, 1.0, 1.0, 1),
        HelloReply(1, "", "", 1, 1, 1, math.nan, 1.0, 1),
        Status(DeviceState.IDLE, -1, 0, 0, 0, FaultCode.NONE, 0),
        Status(9, 0, 0, 0, 0, FaultCode.NONE, 0),
        Data(0, (1, 2), b"\x01"),  # length mismatch
        Data(0, (2**32,), b"\x01"),
        Data(0, (-1,), b"\x01"),
        Data(0, (1.0,), b"\x01"),
        Data(0, (True,), b"\x01"),
        Data(-1, (), b""),
        Data(0, (0,) * (MAX_DATA_SAMPLES + 1), bytes(MAX_DATA_SAMPLES + 1)),
        Data(0, 5, b""),
        UnknownMessage(0x42),
        MalformedMessage(0x02, b"", "bad"),
    ],
    ids=repr,
)
def test_unencodable_values_are_local_errors(msg) -> None:
    with pytest.raises(LocalProtocolError):
        encode_message(msg)


def test_non_message_is_local_error() -> None:
    with pytest.raises(LocalProtocolError):
        encode_message("Hello")  # type: ignore[arg-type]
    with pytest.raises(LocalProtocolError):
        message_type(int)


def test_error_messages_name_the_field() -> None:
    with pytest.raises(LocalProtocolError, match=r"Configure\.cycles"):
        encode_message(cfg(cycles=-1))
    with pytest.raises(RemoteProtocolError, match=r"Configure\.wave"):
        decode_message(0x02, struct.pack("<BdddIIB", 9, 1.0, 1.0, 0.5, 1, 0, 1))


def test_messages_are_frozen_and_hashable() -> None:
    m = Read(1, 2)
    with pytest.raises(dataclasses.FrozenInstanceError):
        m.start = 3  # type: ignore[misc]
    assert len({Read(1, 2), Read(1, 2), Data(0, (1,), b"\x00")}) == 2


def test_clip_utf8() -> None:
    assert clip_utf8("short") == "short"
    assert clip_utf8("x" * 300) == "x" * 255
    clipped = clip_utf8("é" * 200)
    assert clipped == "é" * 127 and len(clipped.encode()) == 254
    encode_message(Nak(ErrorCode.BAD_PARAMETER, clip_utf8("ü" * 1000)))


# ---------------------------------------------------------------------------------------------
# the worked examples of docs/protocol.md are real frames


def test_doc_wire_examples_decode() -> None:
    import pathlib
    import re

    from idmbench.protocol import FrameDecoder, encode_frame

    doc = pathlib.Path(__file__).resolve().parent.parent / "docs" / "protocol.md"
    lines = re.findall(r"^wire:\s+([0-9a-f ]+)$", doc.read_text(encoding="utf-8"), re.M)
    assert len(lines) >= 7
    for line in lines:
        wire = bytes.fromhex(line)
        dec = FrameDecoder()
        dec.receive_data(wire)
        frame = dec.next_frame()
        assert frame is not None and dec.next_frame() is None, line
        t, payload = encode_message(decode_message(frame.msg_type, frame.payload))
        assert encode_frame(t, frame.seq, payload) == wire

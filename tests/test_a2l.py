"""The A2L file as a real reader sees it: pya2ldb parses it without a complaint and finds the layout in it.

pya2ldb does not raise on a syntax error: its C++ parser logs the bad token on
stdout and drops the object it was in, and an IF_DATA that does not fit the AML
is left out of the parsed result. So "parses" here means: no error or warning
on stdout or stderr or in the log, every object of the layout present, and
every IF_DATA section parsed.
"""

from __future__ import annotations

import contextlib
import ctypes
import logging
import os
import re
import sys
from types import SimpleNamespace

import pytest

from a2l.access import CMD_ID, RES_ID
from a2l.layout import CAL_BASE, EPK_ADDRESS, EPK_LENGTH, LAYOUT, MEAS_BASE
from a2l.writer import a2l_text


@contextlib.contextmanager
def _output_to(path):
    """Whatever the process writes to fds 1 and 2 meanwhile, into ``path`` (pya2ldb's C++ side logs there)."""
    libc = ctypes.CDLL(None)
    saved = [os.dup(1), os.dup(2)]
    with open(path, "wb") as f:
        sys.stdout.flush(), sys.stderr.flush(), libc.fflush(None)
        os.dup2(f.fileno(), 1), os.dup2(f.fileno(), 2)
        try:
            yield
        finally:
            sys.stdout.flush(), sys.stderr.flush(), libc.fflush(None)
            for fd, copy in zip((1, 2), saved):
                os.dup2(copy, fd)
                os.close(copy)


class _Records(logging.Handler):
    def __init__(self):
        super().__init__(logging.WARNING)
        self.records: list[logging.LogRecord] = []

    def emit(self, record):
        self.records.append(record)


@pytest.fixture(scope="module")
def a2l(tmp_path_factory):
    """The default A2L parsed once by pya2ldb: the session, its module, the parsed IF_DATA, what it said."""
    hook = sys.excepthook
    import pya2l  # installs rich's traceback handler as sys.excepthook: put the old one back
    from pya2l import model
    from pya2l.api.validate import Validator
    sys.excepthook = hook

    tmp = tmp_path_factory.mktemp("a2l")
    path = tmp / "acc_ecu.a2l"
    path.write_text(a2l_text(), encoding="latin-1")
    records = _Records()
    logging.getLogger("pya2l").addHandler(records)
    try:
        with _output_to(tmp / "pya2ldb.out"):
            session = pya2l.import_a2l(str(path), in_memory=True, progress_bar=False, loglevel="WARN")
            module = session.query(model.Module).one()
            segments = {s.name: s for s in module.mod_par.memory_segment}
            if_data = {"module": session.parse_ifdata(module.if_data),
                       **{n: session.parse_ifdata(s.if_data) for n, s in segments.items() if s.if_data}}
            sections = {"module": len(module.if_data), **{n: len(s.if_data) for n, s in segments.items() if s.if_data}}
    finally:
        logging.getLogger("pya2l").removeHandler(records)
    diagnostics = Validator(session)()  # logs each one as a warning besides: outside the capture
    yield SimpleNamespace(model=model, session=session, module=module, segments=segments, if_data=if_data,
                          sections=sections, diagnostics=diagnostics, records=records.records,
                          output=(tmp / "pya2ldb.out").read_text(errors="replace"))
    session.close()


def test_parses_without_a_complaint(a2l):
    # Only complaints: pya2ldb's progress lines go there too when no logging is set up (pytest -p no:logging).
    assert [line for line in a2l.output.splitlines() if re.search(r"error|warn", line, re.IGNORECASE)] == []
    assert [r.getMessage() for r in a2l.records] == []
    assert {k: len(v) for k, v in a2l.if_data.items()} == a2l.sections == {"module": 1, "calibration": 1}
    # The validator holds names to ISO C90's 32 significant characters; ASAP2 allows far longer ones, and these
    # are the names `acc-hil params` prints.
    long_names = [i.name for i in LAYOUT.by_name.values() if len(i.name) > 32]
    assert [d.text for d in a2l.diagnostics if d.diag_code.name != "INVALID_C_IDENTIFIER"] == []
    assert len([d for d in a2l.diagnostics if d.diag_code.name == "INVALID_C_IDENTIFIER"]) == len(long_names)


def _check_conversion(a2l, item, conversion: str) -> None:
    cm = a2l.session.query(a2l.model.CompuMethod).filter_by(name=conversion).one()
    if item.choices:
        assert cm.conversionType == "TAB_VERB"
        vtab = a2l.session.query(a2l.model.CompuVtab).filter_by(name=cm.compu_tab_ref.conversionTable).one()
        assert [(p.inVal, p.outVal) for p in sorted(vtab.pairs, key=lambda p: p.position)] == \
            [(float(i), c) for i, c in enumerate(item.choices)]
    else:
        assert (cm.conversionType, cm.unit) == ("RAT_FUNC", item.unit)
        k = cm.coeffs
        assert (k.a, k.b, k.c, k.d, k.e, k.f) == (0, 1, 0, 0, 0, 1)  # the identity


def test_every_characteristic_is_there_as_laid_out(a2l):
    chars = {c.name: c for c in a2l.module.characteristic}
    assert list(chars) == [c.name for c in LAYOUT.characteristics]
    layouts = {r.name: r for r in a2l.module.record_layout}
    for c in LAYOUT.characteristics:
        got = chars[c.name]
        assert (got.type, got.address, got.maxDiff) == ("VALUE", c.address, 0), c.name
        assert layouts[got.deposit].fnc_values.datatype == c.datatype, c.name
        assert (got.lowerLimit, got.upperLimit) == c.limits(), c.name
        assert got.longIdentifier == c.doc, c.name
        assert (got.phys_unit.unit if got.phys_unit else "") == c.unit, c.name
        _check_conversion(a2l, c, got.conversion)


def test_every_measurement_is_there_as_laid_out(a2l):
    meas = {m.name: m for m in a2l.module.measurement}
    assert list(meas) == [m.name for m in LAYOUT.measurements]
    for m in LAYOUT.measurements:
        got = meas[m.name]
        assert (got.datatype, got.ecu_address.address, got.resolution, got.accuracy) == (m.datatype, m.address, 0, 0)
        assert (got.lowerLimit, got.upperLimit) == m.limits(), m.name
        assert got.longIdentifier == m.doc, m.name
        assert (got.phys_unit.unit if got.phys_unit else "") == m.unit, m.name
        _check_conversion(a2l, m, got.conversion)


def test_epk_byte_order_and_memory_segments(a2l):
    mod_par = a2l.module.mod_par
    assert mod_par.epk.identifier == LAYOUT.epk
    assert [a.address for a in mod_par.addr_epk] == [EPK_ADDRESS]
    assert a2l.module.mod_common.byte_order.byteOrder == "MSB_LAST"
    assert {n: (s.address, s.size, s.memoryType) for n, s in a2l.segments.items()} == {
        "epk": (EPK_ADDRESS, EPK_LENGTH, "FLASH"),
        "calibration": (CAL_BASE, LAYOUT.cal_size, "FLASH"),
        "measurement": (MEAS_BASE, LAYOUT.meas_size, "RAM"),
    }
    assert a2l.session.query(a2l.model.Project).one().header.version.versionIdentifier == LAYOUT.epk
    # Page 0 (working) may be written, page 1 (reference) not.
    segment = a2l.if_data["calibration"][0]["XCP"][0]["SEGMENT"]
    assert segment[:2] == [0, 2]
    assert [(p[0], p[3]) for p in segment[5]["PAGE"]] == [(0, "XCP_WRITE_ACCESS_DONT_CARE"),
                                                         (1, "XCP_WRITE_ACCESS_NOT_ALLOWED")]


def test_xcp_on_can_interface(a2l):
    [xcp] = a2l.if_data["module"]
    common, [can] = xcp["XCP"][0], xcp["XCP"][1]["XCP_ON_CAN"]
    assert can[0] == 0x0104
    assert {k: can[1][k] for k in ("CAN_ID_MASTER", "CAN_ID_SLAVE", "BAUDRATE")} == \
        {"CAN_ID_MASTER": CMD_ID, "CAN_ID_SLAVE": RES_ID, "BAUDRATE": 500_000}
    assert "MAX_DLC_REQUIRED" not in can[1]
    protocol = common["PROTOCOL_LAYER"]
    assert protocol[:12] == [0x0104, 1000, 2000, 1000, 1000, 1000, 1000, 1000, 8, 8, "BYTE_ORDER_MSB_LAST",
                             "ADDRESS_GRANULARITY_BYTE"]
    options = protocol[12]
    assert {"GET_SEED", "UNLOCK", "DOWNLOAD", "SET_CAL_PAGE", "COPY_CAL_PAGE", "ALLOC_DAQ", "GET_DAQ_CLOCK"} \
        <= set(options["OPTIONAL_CMD"])
    assert options["COMMUNICATION_MODE_SUPPORTED"] == {"BLOCK": {"SLAVE": True, "MASTER": [255, 0]}}
    assert options["SEED_AND_KEY_EXTERNAL_FUNCTION"] == "acc_hil_seed_key"
    daq = common["DAQ"]
    assert daq[:10] == ["DYNAMIC", 4, 1, 0, "OPTIMISATION_TYPE_DEFAULT", "ADDRESS_EXTENSION_FREE",
                        "IDENTIFICATION_FIELD_TYPE_ABSOLUTE", "GRANULARITY_ODT_ENTRY_SIZE_DAQ_BYTE", 7,
                        "NO_OVERLOAD_INDICATION"]
    # One event channel, 0, at the end of every 10 ms tick (TIME_UNIT 6: 1 ms).
    assert daq[10]["EVENT"] == [["tick", "tick", 0, "DAQ", 4, 10, 6, 0]]
    assert daq[10]["TIMESTAMP_SUPPORTED"] == [1, "SIZE_DWORD", "UNIT_1US"]
    assert common["PAG"] == [1]


def test_groups_hold_every_characteristic_once_and_every_measurement(a2l):
    groups = {g.groupName: g for g in a2l.module.group}
    params = groups["params"]
    assert params.root is not None
    held = list(params.ref_characteristic.identifier if params.ref_characteristic else [])
    for table in params.sub_group.identifier:
        held += groups[table].ref_characteristic.identifier
        assert all(n.startswith(f"{table}.") for n in groups[table].ref_characteristic.identifier)
    assert sorted(held) == sorted(c.name for c in LAYOUT.characteristics)
    assert groups["measurements"].ref_measurement.identifier == [m.name for m in LAYOUT.measurements]


def test_options_reach_the_text():
    text = a2l_text(cmd_id=0x123, res_id=0x124, tick_s=0.0125, bitrate=250_000)
    assert "CAN_ID_MASTER 0x123\n" in text and "CAN_ID_SLAVE 0x124\n" in text and "BAUDRATE 250000\n" in text
    assert '/begin EVENT "tick" "tick" 0 DAQ 4 125 5 0 /end EVENT' in text  # 12.5 ms: 125 x 100 us
    assert '"tick" 0 DAQ 4 100 7 0' in a2l_text(tick_s=1.0)                  # 1 s: 100 x 10 ms
    with pytest.raises(ValueError, match="time unit"):
        a2l_text(tick_s=1.5e-10)


def test_same_layout_same_text():
    assert a2l_text() == a2l_text()
    assert f'EPK "{LAYOUT.epk}"' in a2l_text().split("*/")[0]  # the header comment names it


def test_the_slave_holds_every_a2l_item_at_its_a2l_address(a2l):
    """What a calibration tool reads at each address the A2L gives is what the ECU's slave holds there."""
    import struct as st

    from acc_ecu.params import EcuParams
    from acc_ecu.xcp.memory import Memory
    from acc_ecu.xcp.slave import XcpSlave
    from a2l.access import DEV_SECRET
    slave = XcpSlave(Memory(LAYOUT, EcuParams()), DEV_SECRET, 0.01, clock_us=lambda: 0)
    assert slave.handle(bytes([0xFF, 0]))[0][0] == 0xFF   # CONNECT
    sizes = {"UBYTE": 1, "SLONG": 4, "ULONG": 4, "FLOAT32_IEEE": 4}
    layouts = {r.name: r.fnc_values.datatype for r in a2l.module.record_layout}
    defaults = {c.name: c.encode(_field(EcuParams(), c.key)) for c in LAYOUT.characteristics}
    for c in a2l.module.characteristic:
        n = sizes[layouts[c.deposit]]
        answer = slave.handle(bytes([0xF4, n, 0, 0, *st.pack("<I", c.address)]))[0]   # SHORT_UPLOAD
        assert answer[1:] == defaults[c.name], c.name
    for m in a2l.module.measurement:
        answer = slave.handle(bytes([0xF4, sizes[m.datatype], 0, 0, *st.pack("<I", m.ecu_address.address)]))[0]
        assert answer[0] == 0xFF and len(answer) == 1 + sizes[m.datatype], m.name


def _field(obj, key):
    for k in key:
        obj = getattr(obj, k)
    return obj

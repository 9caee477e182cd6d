"""The A2L file: the ECU's memory image and XCP-on-CAN interface as ASAM MCD-2 MC (ASAP2 1.71) text.

:func:`a2l_text` writes, from :mod:`a2l.layout` alone, what a calibration tool
needs to reach the ECU: the EPK and the memory segments (the calibration
segment with its working page 0 in RAM and its reference page 1 in flash, which
XCP may not write); a CHARACTERISTIC (a scalar VALUE) for each parameter and a
MEASUREMENT for each measured variable, at the layout's addresses with its
datatype, limits and unit, choices and booleans as verbal tables (the index
is the value); one GROUP per parameter table; and the XCP interface as IF_DATA
of the standard XCP AML, which the file carries so that any tool can read it.
The same layout always gives the same text, whose EPK is the one the ECU
holds at ``ADDR_EPK``.

Written by hand: no well-kept Python library writes A2L (pya2ldb reads A2L
into a database, which the tests use to check this text, but is GPL and slow to
build a file with).
"""

from __future__ import annotations

import re
from collections.abc import Iterable

from a2l.access import CMD_ID, KEY_LENGTH, RES_ID, SECRET_ENV, SEED_LENGTH
from a2l.layout import (A2L_NAME, CAL_BASE, CAL_SEGMENT, EPK_ADDRESS, EPK_LENGTH, ID_TEXT, LAYOUT, MEAS_BASE,
                        MAX_DAQ, REFERENCE_PAGE, WORKING_PAGE, Item, Layout, event_cycle)

_TICK_EVENT = 0       # the one event channel: the end of every ECU tick
# T1 a command, T2 a long one (BUILD_CHECKSUM); T3-T7 time programming and pre-actions, which this ECU has none of.
_TIMEOUTS_MS = (1000, 2000, 1000, 1000, 1000, 1000, 1000)
_LONG_ID_CHARS = 250  # a longer doc is cut: a long identifier is one line in a tool
_BOOL = ("false", "true")

# The part of the ASAM MCD-1 XCP V1.0 AML (ASAM's published interface definition, as in XCP_common and
# XCP_on_CAN) that this file's IF_DATA uses: no programming (PGM), no transport layer but CAN.
_XCP_AML = """\
/begin A2ML
  struct Protocol_Layer {
    uint;   /* XCP protocol layer version */
    uint;   /* T1 [ms] */
    uint;   /* T2 [ms] */
    uint;   /* T3 [ms] */
    uint;   /* T4 [ms] */
    uint;   /* T5 [ms] */
    uint;   /* T6 [ms] */
    uint;   /* T7 [ms] */
    uchar;  /* MAX_CTO */
    uint;   /* MAX_DTO */
    enum { "BYTE_ORDER_MSB_LAST" = 0, "BYTE_ORDER_MSB_FIRST" = 1 };
    enum { "ADDRESS_GRANULARITY_BYTE" = 1, "ADDRESS_GRANULARITY_WORD" = 2, "ADDRESS_GRANULARITY_DWORD" = 4 };
    taggedstruct {
      ("OPTIONAL_CMD" enum {
        "GET_COMM_MODE_INFO" = 0xFB, "GET_ID" = 0xFA, "SET_REQUEST" = 0xF9, "GET_SEED" = 0xF8,
        "UNLOCK" = 0xF7, "SET_MTA" = 0xF6, "UPLOAD" = 0xF5, "SHORT_UPLOAD" = 0xF4, "BUILD_CHECKSUM" = 0xF3,
        "TRANSPORT_LAYER_CMD" = 0xF2, "USER_CMD" = 0xF1, "DOWNLOAD" = 0xF0, "DOWNLOAD_NEXT" = 0xEF,
        "DOWNLOAD_MAX" = 0xEE, "SHORT_DOWNLOAD" = 0xED, "MODIFY_BITS" = 0xEC, "SET_CAL_PAGE" = 0xEB,
        "GET_CAL_PAGE" = 0xEA, "GET_PAG_PROCESSOR_INFO" = 0xE9, "GET_SEGMENT_INFO" = 0xE8,
        "GET_PAGE_INFO" = 0xE7, "SET_SEGMENT_MODE" = 0xE6, "GET_SEGMENT_MODE" = 0xE5,
        "COPY_CAL_PAGE" = 0xE4, "CLEAR_DAQ_LIST" = 0xE3, "SET_DAQ_PTR" = 0xE2, "WRITE_DAQ" = 0xE1,
        "SET_DAQ_LIST_MODE" = 0xE0, "GET_DAQ_LIST_MODE" = 0xDF, "START_STOP_DAQ_LIST" = 0xDE,
        "START_STOP_SYNCH" = 0xDD, "GET_DAQ_CLOCK" = 0xDC, "READ_DAQ" = 0xDB,
        "GET_DAQ_PROCESSOR_INFO" = 0xDA, "GET_DAQ_RESOLUTION_INFO" = 0xD9, "GET_DAQ_LIST_INFO" = 0xD8,
        "GET_DAQ_EVENT_INFO" = 0xD7, "FREE_DAQ" = 0xD6, "ALLOC_DAQ" = 0xD5, "ALLOC_ODT" = 0xD4,
        "ALLOC_ODT_ENTRY" = 0xD3, "PROGRAM_START" = 0xD2, "PROGRAM_CLEAR" = 0xD1, "PROGRAM" = 0xD0,
        "PROGRAM_RESET" = 0xCF, "GET_PGM_PROCESSOR_INFO" = 0xCE, "GET_SECTOR_INFO" = 0xCD,
        "PROGRAM_PREPARE" = 0xCC, "PROGRAM_FORMAT" = 0xCB, "PROGRAM_NEXT" = 0xCA, "PROGRAM_MAX" = 0xC9,
        "PROGRAM_VERIFY" = 0xC8
      })*;
      "COMMUNICATION_MODE_SUPPORTED" taggedunion {
        "BLOCK" taggedstruct {
          "SLAVE";
          "MASTER" struct {
            uchar;  /* MAX_BS */
            uchar;  /* MIN_ST */
          };
        };
        "INTERLEAVED" uchar;  /* QUEUE_SIZE */
      };
      "SEED_AND_KEY_EXTERNAL_FUNCTION" char[256];  /* name of the seed & key function */
    };
  };

  struct Daq {
    enum { "STATIC" = 0, "DYNAMIC" = 1 };
    uint;   /* MAX_DAQ */
    uint;   /* MAX_EVENT_CHANNEL */
    uchar;  /* MIN_DAQ */
    enum {
      "OPTIMISATION_TYPE_DEFAULT" = 0, "OPTIMISATION_TYPE_ODT_TYPE_16" = 1, "OPTIMISATION_TYPE_ODT_TYPE_32" = 2,
      "OPTIMISATION_TYPE_ODT_TYPE_64" = 3, "OPTIMISATION_TYPE_ODT_TYPE_ALIGNMENT" = 4,
      "OPTIMISATION_TYPE_MAX_ENTRY_SIZE" = 5
    };
    enum { "ADDRESS_EXTENSION_FREE" = 0, "ADDRESS_EXTENSION_ODT" = 1, "ADDRESS_EXTENSION_DAQ" = 3 };
    enum {
      "IDENTIFICATION_FIELD_TYPE_ABSOLUTE" = 0, "IDENTIFICATION_FIELD_TYPE_RELATIVE_BYTE" = 1,
      "IDENTIFICATION_FIELD_TYPE_RELATIVE_WORD" = 2, "IDENTIFICATION_FIELD_TYPE_RELATIVE_WORD_ALIGNED" = 3
    };
    enum {
      "GRANULARITY_ODT_ENTRY_SIZE_DAQ_BYTE" = 1, "GRANULARITY_ODT_ENTRY_SIZE_DAQ_WORD" = 2,
      "GRANULARITY_ODT_ENTRY_SIZE_DAQ_DWORD" = 4, "GRANULARITY_ODT_ENTRY_SIZE_DAQ_DLONG" = 8
    };
    uchar;  /* MAX_ODT_ENTRY_SIZE_DAQ */
    enum { "NO_OVERLOAD_INDICATION" = 0, "OVERLOAD_INDICATION_PID" = 1, "OVERLOAD_INDICATION_EVENT" = 2 };
    taggedstruct {
      "PRESCALER_SUPPORTED";
      "RESUME_SUPPORTED";
      block "STIM" struct {
        enum {
          "GRANULARITY_ODT_ENTRY_SIZE_STIM_BYTE" = 1, "GRANULARITY_ODT_ENTRY_SIZE_STIM_WORD" = 2,
          "GRANULARITY_ODT_ENTRY_SIZE_STIM_DWORD" = 4, "GRANULARITY_ODT_ENTRY_SIZE_STIM_DLONG" = 8
        };
        uchar;  /* MAX_ODT_ENTRY_SIZE_STIM */
        taggedstruct { "BIT_STIM_SUPPORTED"; };
      };
      block "TIMESTAMP_SUPPORTED" struct {
        uint;  /* TIMESTAMP_TICKS */
        enum { "NO_TIME_STAMP" = 0, "SIZE_BYTE" = 1, "SIZE_WORD" = 2, "SIZE_DWORD" = 4 };
        enum {
          "UNIT_1NS" = 0, "UNIT_10NS" = 1, "UNIT_100NS" = 2, "UNIT_1US" = 3, "UNIT_10US" = 4,
          "UNIT_100US" = 5, "UNIT_1MS" = 6, "UNIT_10MS" = 7, "UNIT_100MS" = 8, "UNIT_1S" = 9
        };
        taggedstruct { "TIMESTAMP_FIXED"; };
      };
      "PID_OFF_SUPPORTED";
      (block "DAQ_LIST" struct {
        uint;  /* DAQ_LIST_NUMBER */
        taggedstruct {
          "DAQ_LIST_TYPE" enum { "DAQ" = 1, "STIM" = 2, "DAQ_STIM" = 3 };
          "MAX_ODT" uchar;
          "MAX_ODT_ENTRIES" uchar;
          "FIRST_PID" uchar;
          "EVENT_FIXED" uint;
          block "PREDEFINED" taggedstruct {
            (block "ODT" struct {
              uchar;  /* ODT number */
              taggedstruct {
                ("ODT_ENTRY" struct {
                  uchar;  /* ODT_ENTRY number */
                  ulong;  /* address of element */
                  uchar;  /* address extension of element */
                  uchar;  /* size of element [AG] */
                  uchar;  /* BIT_OFFSET */
                })*;
              };
            })*;
          };
        };
      })*;
      (block "EVENT" struct {
        char[101];  /* EVENT_CHANNEL_NAME */
        char[9];    /* EVENT_CHANNEL_SHORT_NAME */
        uint;       /* EVENT_CHANNEL_NUMBER */
        enum { "DAQ" = 1, "STIM" = 2, "DAQ_STIM" = 3 };
        uchar;  /* MAX_DAQ_LIST */
        uchar;  /* TIME_CYCLE */
        uchar;  /* TIME_UNIT */
        uchar;  /* PRIORITY */
      })*;
    };
  };

  struct Pag {
    uchar;  /* MAX_SEGMENTS */
    taggedstruct { "FREEZE_SUPPORTED"; };
  };

  struct Segment {  /* for MEMORY_SEGMENT */
    uchar;  /* SEGMENT_NUMBER */
    uchar;  /* number of pages */
    uchar;  /* ADDRESS_EXTENSION */
    uchar;  /* COMPRESSION_METHOD */
    uchar;  /* ENCRYPTION_METHOD */
    taggedstruct {
      block "CHECKSUM" struct {
        enum {
          "XCP_ADD_11" = 1, "XCP_ADD_12" = 2, "XCP_ADD_14" = 3, "XCP_ADD_22" = 4, "XCP_ADD_24" = 5,
          "XCP_ADD_44" = 6, "XCP_CRC_16" = 7, "XCP_CRC_16_CITT" = 8, "XCP_CRC_32" = 9,
          "XCP_USER_DEFINED" = 255
        };
        taggedstruct {
          "MAX_BLOCK_SIZE" ulong;
          "EXTERNAL_FUNCTION" char[256];  /* name of the checksum function */
        };
      };
      (block "PAGE" struct {
        uchar;  /* PAGE_NUMBER */
        enum {
          "ECU_ACCESS_NOT_ALLOWED" = 0, "ECU_ACCESS_WITHOUT_XCP_ONLY" = 1, "ECU_ACCESS_WITH_XCP_ONLY" = 2,
          "ECU_ACCESS_DONT_CARE" = 3
        };
        enum {
          "XCP_READ_ACCESS_NOT_ALLOWED" = 0, "XCP_READ_ACCESS_WITHOUT_ECU_ONLY" = 1,
          "XCP_READ_ACCESS_WITH_ECU_ONLY" = 2, "XCP_READ_ACCESS_DONT_CARE" = 3
        };
        enum {
          "XCP_WRITE_ACCESS_NOT_ALLOWED" = 0, "XCP_WRITE_ACCESS_WITHOUT_ECU_ONLY" = 1,
          "XCP_WRITE_ACCESS_WITH_ECU_ONLY" = 2, "XCP_WRITE_ACCESS_DONT_CARE" = 3
        };
        taggedstruct { "INIT_SEGMENT" uchar; };  /* the segment that initialises this page */
      })*;
      (block "ADDRESS_MAPPING" struct {
        ulong;  /* source address */
        ulong;  /* destination address */
        ulong;  /* length */
      })*;
      "PGM_VERIFY" ulong;
    };
  };

  taggedstruct Common_Parameters {
    block "PROTOCOL_LAYER" struct Protocol_Layer;
    block "SEGMENT" struct Segment;
    block "DAQ" struct Daq;
    block "PAG" struct Pag;
  };

  struct CAN_Parameters {
    uint;  /* XCP on CAN version */
    taggedstruct {
      "CAN_ID_BROADCAST" ulong;  /* auto-detection CAN id */
      "CAN_ID_MASTER" ulong;     /* CMD/STIM CAN id */
      "CAN_ID_SLAVE" ulong;      /* RES/ERR/EV/SERV/DAQ CAN id */
      "BAUDRATE" ulong;          /* [Hz] */
      "SAMPLE_POINT" uchar;      /* [% of the bit time] */
      "SAMPLE_RATE" enum { "SINGLE" = 1, "TRIPLE" = 3 };
      "BTL_CYCLES" uchar;        /* slots per bit time */
      "SJW" uchar;
      "SYNC_EDGE" enum { "SINGLE" = 1, "DUAL" = 2 };
      "MAX_DLC_REQUIRED";        /* master-to-slave frames always 8 bytes */
      (block "DAQ_LIST_CAN_ID" struct {
        uint;  /* DAQ_LIST_NUMBER */
        taggedstruct { "VARIABLE"; "FIXED" ulong; };
      })*;
    };
  };

  block "IF_DATA" taggedunion if_data {
    "XCP" struct {
      taggedstruct Common_Parameters;  /* default parameters */
      taggedstruct {
        block "XCP_ON_CAN" struct {
          struct CAN_Parameters;
          taggedstruct Common_Parameters;  /* overruling the defaults */
        };
      };
    };
  };
/end A2ML"""

# What the slave implements beyond the mandatory CONNECT, DISCONNECT, GET_STATUS and SYNCH (which the AML's
# OPTIONAL_CMD cannot name).
_OPTIONAL_CMDS = (
    "GET_COMM_MODE_INFO", "GET_ID", "SET_MTA", "UPLOAD", "SHORT_UPLOAD", "BUILD_CHECKSUM", "DOWNLOAD",
    "DOWNLOAD_NEXT", "GET_SEED", "UNLOCK", "SET_CAL_PAGE", "GET_CAL_PAGE", "COPY_CAL_PAGE",
    "GET_PAG_PROCESSOR_INFO", "GET_SEGMENT_INFO", "GET_PAGE_INFO", "GET_DAQ_PROCESSOR_INFO",
    "GET_DAQ_RESOLUTION_INFO", "GET_DAQ_EVENT_INFO", "FREE_DAQ", "ALLOC_DAQ", "ALLOC_ODT", "ALLOC_ODT_ENTRY",
    "SET_DAQ_PTR", "WRITE_DAQ", "SET_DAQ_LIST_MODE", "GET_DAQ_LIST_MODE", "START_STOP_DAQ_LIST",
    "START_STOP_SYNCH", "GET_DAQ_CLOCK",
)


def a2l_text(layout: Layout = LAYOUT, *, cmd_id: int = CMD_ID, res_id: int = RES_ID, tick_s: float = 0.010,
             bitrate: int = 500_000) -> str:
    """The A2L file for the ECU with this layout, reached on these CAN ids at this bitrate [bit/s], whose DAQ
    event comes every ``tick_s``. ValueError if two units would share one COMPU_METHOD name or the tick is no
    whole number of an XCP time unit."""
    items = (*layout.characteristics, *layout.measurements)
    conversion, conversions = _conversions(items)
    body = [
        _XCP_AML,
        # Intel byte order, as CONNECT reports it; ALIGNMENT 1: no alignment is required (the layout aligns each
        # value to its size anyway).
        "/begin MOD_COMMON \"\"\n  BYTE_ORDER MSB_LAST\n" + "".join(
            f"  ALIGNMENT_{t} 1\n" for t in ("BYTE", "WORD", "LONG", "INT64", "FLOAT16_IEEE", "FLOAT32_IEEE",
                                            "FLOAT64_IEEE")) + "/end MOD_COMMON",
        _mod_par(layout),
        _xcp(cmd_id, res_id, tick_s, bitrate),
        *(f"/begin RECORD_LAYOUT RL.{t}\n  FNC_VALUES 1 {t} COLUMN_DIR DIRECT\n/end RECORD_LAYOUT"
          for t in dict.fromkeys(c.datatype for c in layout.characteristics)),
        *conversions,
        *(_characteristic(c, conversion[c.name]) for c in layout.characteristics),
        *(_measurement(m, conversion[m.name]) for m in layout.measurements),
        *_groups(layout),
    ]
    return "\n".join([
        f"/* {A2L_NAME}.a2l: the ACC ECU's measurement and calibration description (ASAM MCD-2 MC 1.71).",
        "   Generated by `acc-hil xcp a2l` from the ECU's declarations (acc_ecu.params and the measured",
        f"   variables); regenerate rather than edit. EPK {_string(layout.epk)} */",
        "ASAP2_VERSION 1 71",
        f"/begin PROJECT {A2L_NAME} {_string(ID_TEXT)}",
        f"  /begin HEADER {_string('generated by acc-hil xcp a2l')}\n    VERSION {_string(layout.epk)}\n  /end HEADER",
        f"  /begin MODULE {A2L_NAME} {_string(ID_TEXT)}",
        *(_indent(b) for b in body),
        "  /end MODULE",
        "/end PROJECT",
        "",
    ])


def _mod_par(layout: Layout) -> str:
    def segment(name: str, doc: str, kind: str, address: int, size: int, if_data: str = "") -> str:
        return (f"  /begin MEMORY_SEGMENT {name} {_string(doc)} {kind} 0x{address:08X} 0x{size:X} -1 -1 -1 -1 -1\n"
                f"{if_data}  /end MEMORY_SEGMENT")

    # The ECU may run on either page and XCP may read either, at any time: the emulator has no flash sequencing.
    pages = (f"        /begin PAGE {WORKING_PAGE} ECU_ACCESS_DONT_CARE XCP_READ_ACCESS_DONT_CARE "
             f"XCP_WRITE_ACCESS_DONT_CARE /end PAGE\n"
             f"        /begin PAGE {REFERENCE_PAGE} ECU_ACCESS_DONT_CARE XCP_READ_ACCESS_DONT_CARE "
             f"XCP_WRITE_ACCESS_NOT_ALLOWED /end PAGE\n")
    cal_if_data = (f"    /begin IF_DATA XCP\n      /begin SEGMENT {CAL_SEGMENT} 2 0 0 0\n{pages}"
                   "      /end SEGMENT\n    /end IF_DATA\n")
    return "\n".join([
        f"/begin MOD_PAR {_string('the ECU image of a2l.layout')}",
        f"  ADDR_EPK 0x{EPK_ADDRESS:08X}",
        f"  EPK {_string(layout.epk)}",
        segment("epk", "EPK: the layout's hash, ASCII", "DATA FLASH INTERN", EPK_ADDRESS, EPK_LENGTH),
        segment("calibration", "calibration segment: page 0 working (RAM), page 1 reference (flash)",
                "DATA FLASH INTERN", CAL_BASE, layout.cal_size, cal_if_data),
        segment("measurement", "measurement RAM, filled after every tick", "VARIABLES RAM INTERN", MEAS_BASE,
                layout.meas_size),
        "/end MOD_PAR",
    ])


def _xcp(cmd_id: int, res_id: int, tick_s: float, bitrate: int) -> str:
    cycle, unit = event_cycle(tick_s)
    return "\n".join([
        "/begin IF_DATA XCP",
        "  /begin PROTOCOL_LAYER",
        f"    0x0104 {' '.join(map(str, _TIMEOUTS_MS))} 8 8 BYTE_ORDER_MSB_LAST ADDRESS_GRANULARITY_BYTE",
        *(f"    OPTIONAL_CMD {c}" for c in _OPTIONAL_CMDS),
        "    COMMUNICATION_MODE_SUPPORTED BLOCK SLAVE MASTER 255 0",
        "    /* Seed & key (a2l.access): CAL/PAG and DAQ are locked after CONNECT. GET_SEED gives",
        f"       {SEED_LENGTH} random bytes; the key is the first {KEY_LENGTH} bytes of HMAC-SHA256(secret, "
        "resource byte + seed).",
        f"       The secret is the file --xcp-secret-file names, else {SECRET_ENV}, else the",
        "       development secret. Access control against mistakes, not security: keep XCP on a private bus. */",
        "    SEED_AND_KEY_EXTERNAL_FUNCTION \"acc_hil_seed_key\"",
        "  /end PROTOCOL_LAYER",
        "  /begin DAQ",
        f"    DYNAMIC {MAX_DAQ} 1 0 OPTIMISATION_TYPE_DEFAULT ADDRESS_EXTENSION_FREE",
        "    IDENTIFICATION_FIELD_TYPE_ABSOLUTE GRANULARITY_ODT_ENTRY_SIZE_DAQ_BYTE",
        "    7 NO_OVERLOAD_INDICATION",  # 7: a DTO's 8 bytes less the PID
        "    PRESCALER_SUPPORTED",
        "    /begin TIMESTAMP_SUPPORTED 1 SIZE_DWORD UNIT_1US /end TIMESTAMP_SUPPORTED",
        f"    /begin EVENT \"tick\" \"tick\" {_TICK_EVENT} DAQ {MAX_DAQ} {cycle} {unit} 0 /end EVENT",
        "  /end DAQ",
        "  /begin PAG 1 /end PAG",
        "  /begin XCP_ON_CAN",
        "    0x0104",
        f"    CAN_ID_MASTER 0x{cmd_id:X}",
        f"    CAN_ID_SLAVE 0x{res_id:X}",
        f"    BAUDRATE {bitrate}",
        "    SAMPLE_POINT 75 SAMPLE_RATE SINGLE BTL_CYCLES 8 SJW 1 SYNC_EDGE SINGLE",  # a usual bit timing
        "  /end XCP_ON_CAN",
        "/end IF_DATA",
    ])


def _conversions(items: Iterable[Item]) -> tuple[dict[str, str], list[str]]:
    """({item name: COMPU_METHOD name}, the COMPU_METHOD and COMPU_VTAB texts): one per unit, one per choice list."""
    of_item: dict[str, str] = {}
    by_key: dict[tuple, str] = {}
    texts: dict[str, str] = {}
    for item in items:
        key = ("choices", item.choices) if item.choices else ("unit", item.unit)
        if key not in by_key:
            name, text = _tab_verb(item) if item.choices else _rat_func(item.unit)
            if name in texts:
                raise ValueError(f"{key[1]!r} and another {key[0]} both give COMPU_METHOD {name}")
            by_key[key], texts[name] = name, text
        of_item[item.name] = by_key[key]
    return of_item, list(texts.values())


def _rat_func(unit: str) -> tuple[str, str]:
    """The identity, in this unit."""
    name = "CM." + (_ident(unit) or ("dimensionless" if unit else "none"))
    return name, (f"/begin COMPU_METHOD {name} \"\" RAT_FUNC \"%12.6\" {_string(unit)}\n"
                  "  COEFFS 0 1 0 0 0 1\n/end COMPU_METHOD")


def _tab_verb(item: Item) -> tuple[str, str]:
    """A choice list's index shown as its name; the first item with the list names it (booleans: bool)."""
    key = "bool" if item.choices == _BOOL else item.name
    name, vtab = f"CM.choice.{key}", f"VT.{key}"
    pairs = "".join(f"  {i} {_string(c)}\n" for i, c in enumerate(item.choices))
    return name, (f"/begin COMPU_METHOD {name} \"\" TAB_VERB \"%4.0\" \"\"\n  COMPU_TAB_REF {vtab}\n"
                  f"/end COMPU_METHOD\n/begin COMPU_VTAB {vtab} \"\" TAB_VERB {len(item.choices)}\n"
                  f"{pairs}/end COMPU_VTAB")


def _characteristic(c: Item, conversion: str) -> str:
    lo, hi = c.limits()
    return (f"/begin CHARACTERISTIC {c.name} {_long_id(c.doc)} VALUE 0x{c.address:08X} RL.{c.datatype} 0 "
            f"{conversion} {lo!r} {hi!r}\n{_options(c)}/end CHARACTERISTIC")


def _measurement(m: Item, conversion: str) -> str:
    lo, hi = m.limits()
    return (f"/begin MEASUREMENT {m.name} {_long_id(m.doc)} {m.datatype} {conversion} 0 0 {lo!r} {hi!r}\n"
            f"  ECU_ADDRESS 0x{m.address:08X}\n{_options(m)}/end MEASUREMENT")


def _options(item: Item) -> str:
    """An integer shown without decimals; the unit where there is one."""
    fmt = '  FORMAT "%11.0"\n' if item.kind != "f32" and not item.choices else ""
    return fmt + (f"  PHYS_UNIT {_string(item.unit)}\n" if item.unit else "")


def _groups(layout: Layout) -> list[str]:
    """``params``: one sub-group per parameter table (the name before the dot), the untabled parameters
    themselves; ``measurements``: every measurement."""
    tables: dict[str, list[str]] = {}
    for c in layout.characteristics:
        tables.setdefault(c.name.partition(".")[0] if "." in c.name else "", []).append(c.name)
    top = tables.pop("", [])

    def group(name: str, doc: str, refs: str, root: bool = False) -> str:
        return f"/begin GROUP {name} {_string(doc)}{' ROOT' if root else ''}\n{refs}/end GROUP"

    def ref(kind: str, names: list[str]) -> str:
        return f"  /begin {kind}\n" + "".join(f"    {n}\n" for n in names) + f"  /end {kind}\n" if names else ""

    return [
        group("params", "calibration parameters, as acc-hil params shows them",
              ref("REF_CHARACTERISTIC", top) + ref("SUB_GROUP", list(tables)), root=True),
        *(group(t, f"[{t}] parameters", ref("REF_CHARACTERISTIC", names)) for t, names in tables.items()),
        group("measurements", "measured variables, filled after every tick", ref("REF_MEASUREMENT",
              [m.name for m in layout.measurements]), root=True),
    ]


def _long_id(doc: str) -> str:
    text = " ".join(doc.split())
    return _string(text if len(text) <= _LONG_ID_CHARS else text[:_LONG_ID_CHARS - 3].rstrip() + "...")


def _string(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _ident(unit: str) -> str:
    """A unit as the tail of an A2L identifier: m/s^2 -> m_per_s2, %/(m/s^2) -> pct_per_m_per_s2."""
    text = unit.replace("%", "pct").replace("/", "_per_").replace("^", "")
    return re.sub(r"[^A-Za-z0-9]+", "_", text).strip("_")


def _indent(block: str) -> str:
    return "\n".join(("    " + line) if line else line for line in block.splitlines())

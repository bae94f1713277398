"""The trasse MCAP layout: channel names, schemas, encodings. The one place that defines them.

Every writer (logger, simulator, importers, matcher) and every reader (replay, exporters,
evaluation) goes through this module, so a recording made by one is understood by all.

Conventions (documented for users in the README):

* ``log_time`` is host receive time (``t_ns``), ``publish_time`` the source's time when it has
  one (kernel CAN timestamp, GNSS UTC fix time), else host time again.
* Raw CAN: one channel per bus, ``/can/<bus>/raw``, protobuf ``trasse.CanFrame``; the schema is
  a serialized ``FileDescriptorSet`` stored in the file, so the stock ``mcap`` reader with
  ``mcap-protobuf-support`` decodes it without trasse.
* Everything else is JSON with a JSON Schema: NMEA ``/nmea/<port>/raw``, decoded fixes
  ``/gnss/<port>/fix`` (Foxglove's ``foxglove.LocationFix`` plus a ``gnss`` object with the
  receiver's quality fields), decoded CAN signals ``/can/<bus>/signals``, ``/diagnostics``,
  ``/truth/pose``, ``/truth/route``, ``/match/position``.
* Vehicle signals that did not come from a CAN bus (imported sensor logs such as GENIVI's,
  an IMU): ``/vehicle/<source>/signals``, JSON ``trasse.VehicleSignals``: a ``message`` name
  and ``signals`` named in snake case with their unit (:data:`VEHICLE_SIGNAL_UNITS`).
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import asdict
from functools import cache
from typing import TYPE_CHECKING, Any

from vehicle import _canwire  # the CanFrame wire format compiled (a required build)
from vehicle.records import (
    CanFrame,
    Diagnostic,
    FixQuality,
    GnssFix,
    MatchedPosition,
    NmeaSentence,
    TruthPose,
)

if TYPE_CHECKING:
    from google.protobuf import descriptor_pb2

_canwire.set_frame_type(CanFrame)

PROFILE = "trasse"
METADATA_NAME = "trasse.recording"
LAYOUT_VERSION = "1"

DIAGNOSTICS_TOPIC = "/diagnostics"
TRUTH_POSE_TOPIC = "/truth/pose"
TRUTH_ROUTE_TOPIC = "/truth/route"
MATCH_POSITION_TOPIC = "/match/position"
# Foxglove's well-known map messages (builders: vehicle.foxglove_messages)
MATCH_FIX_TOPIC = "/match/fix"  # foxglove.LocationFix of the matched position
TRUTH_FIX_TOPIC = "/truth/fix"  # foxglove.LocationFix of the simulated truth
MATCH_ROUTE_TOPIC = "/match/route"  # foxglove.GeoJSON: matched route and candidate roads
_FOXGLOVE_KINDS = {MATCH_FIX_TOPIC: "location_fix", TRUTH_FIX_TOPIC: "location_fix",
                   MATCH_ROUTE_TOPIC: "geojson"}

_NAME_RE = re.compile(r"[^A-Za-z0-9_.-]+")


class UndecodablePayload(ValueError):
    """A message on a layout topic whose payload is not what the layout defines (foreign or
    corrupt bytes, JSON of the wrong shape or types). Readers skip and count it: one bad
    message is never the end of a run."""


def stream_name(name: str) -> str:
    """Topic-safe name of a bus or port: ``/dev/ttyUSB0`` -> ``ttyUSB0``,
    ``/dev/pts/3`` -> ``pts3`` (a bare number says too little about a path)."""
    parts = name.rstrip("/").rsplit("/", 2)
    base = parts[-1] or name
    if base.isdigit() and len(parts) > 1 and parts[-2]:
        base = parts[-2] + base
    return _NAME_RE.sub("_", base).strip("_") or "unnamed"


def can_raw_topic(bus: str) -> str:
    return f"/can/{stream_name(bus)}/raw"


def can_signals_topic(bus: str) -> str:
    return f"/can/{stream_name(bus)}/signals"


def nmea_raw_topic(port: str) -> str:
    return f"/nmea/{stream_name(port)}/raw"


def gnss_fix_topic(port: str) -> str:
    return f"/gnss/{stream_name(port)}/fix"


def vehicle_signals_topic(source: str) -> str:
    return f"/vehicle/{stream_name(source)}/signals"


#: signal name -> meaning and unit, for ``/vehicle/<source>/signals`` (sign conventions as the
#: bench DBC: yaw rate positive to the left, i.e. counter-clockwise seen from above)
VEHICLE_SIGNAL_UNITS = {
    "speed_mps": "vehicle speed [m/s]",
    "yaw_rate_dps": "yaw rate [deg/s], positive = left (counter-clockwise)",
    "pitch_rate_dps": "pitch rate [deg/s]",
    "roll_rate_dps": "roll rate [deg/s]",
    "odometer_m": "odometer reading [m] (wraps as the source's counter does)",
    "direction": "driving direction: 1 forward, -1 reverse, 0 standstill or unknown",
    "temperature_c": "sensor temperature [°C]",
    # wheel ticks that did not come as CAN pulse counters (GENIVI logs); vehicle.wheel_ticks
    # turns them into the odometer's wheel pulses
    **{f"wheel_ticks_{w}": f"{w} wheel ticks in the message's interval [1], negative reversing"
       for w in ("front_left", "front_right", "rear_left", "rear_right")},
    **{f"wheel_counter_{w}": f"{w} running wheel tick counter [1] (wraps at a vehicle-specific"
       " value; no direction)" for w in ("front_left", "front_right", "rear_left", "rear_right",
                                          "average")},
    "wheel_ticks_per_revolution": "wheel ticks per revolution [1]",
    "wheel_circumference_m": "tyre rolling circumference [m]",
    "measurement_interval_s": "interval the wheel ticks were counted over [s]",
    "wheel_gap": "1: wheel ticks were lost before this message (GENIVI WHEEL_STATUS_GAP)",
}


def topic_kind(topic: str) -> str:
    """Which record a topic carries: ``can``, ``can_signals``, ``nmea``, ``fix``, ``diagnostic``,
    ``truth_pose``, ``truth_route``, ``match``, ``vehicle_signals`` or ``other``."""
    if topic == DIAGNOSTICS_TOPIC:
        return "diagnostic"
    if topic == TRUTH_POSE_TOPIC:
        return "truth_pose"
    if topic == TRUTH_ROUTE_TOPIC:
        return "truth_route"
    if topic == MATCH_POSITION_TOPIC:
        return "match"
    if topic in _FOXGLOVE_KINDS:
        return _FOXGLOVE_KINDS[topic]
    parts = topic.split("/")
    if len(parts) == 4 and parts[0] == "":
        kind = {("can", "raw"): "can", ("can", "signals"): "can_signals",
                ("nmea", "raw"): "nmea", ("gnss", "fix"): "fix",
                ("vehicle", "signals"): "vehicle_signals"}.get((parts[1], parts[3]))
        if kind:
            return kind
    return "other"


# --------------------------------------------------------------------------- raw CAN (protobuf)

CAN_FRAME_SCHEMA_NAME = "trasse.CanFrame"
#: protobuf's FieldDescriptorProto.Type numbers (descriptor.proto), spelled out so that reading
#: a recording does not import the protobuf library (its import is ~25 ms of every start-up;
#: only the schema's writer and unusual payloads need it)
_TYPE_UINT64, _TYPE_BOOL, _TYPE_BYTES, _TYPE_UINT32 = 4, 8, 12, 13
_CAN_FIELDS = (
    # name, number, type
    ("id", 1, _TYPE_UINT32),
    ("extended", 2, _TYPE_BOOL),
    ("dlc", 3, _TYPE_UINT32),
    ("data", 4, _TYPE_BYTES),
    ("fd", 5, _TYPE_BOOL),
    ("bitrate_switch", 6, _TYPE_BOOL),
    ("error_state_indicator", 7, _TYPE_BOOL),
    ("error_frame", 8, _TYPE_BOOL),
    ("remote", 9, _TYPE_BOOL),
    ("source_time_ns", 10, _TYPE_UINT64),
)


def _can_file_descriptor() -> descriptor_pb2.FileDescriptorProto:
    from google.protobuf import descriptor_pb2

    # Built in code rather than from a .proto so no protoc step is needed at install time.
    fdp = descriptor_pb2.FileDescriptorProto(
        name="trasse/can_frame.proto", package="trasse", syntax="proto3"
    )
    msg = fdp.message_type.add(name="CanFrame")
    for name, number, ftype in _CAN_FIELDS:
        msg.field.add(
            name=name,
            number=number,
            type=ftype,
            label=descriptor_pb2.FieldDescriptorProto.LABEL_OPTIONAL,
        )
    return fdp


@cache
def can_frame_schema_data() -> bytes:
    """The serialized ``FileDescriptorSet`` stored as the raw CAN channel's schema."""
    from google.protobuf import descriptor_pb2

    return descriptor_pb2.FileDescriptorSet(file=[_can_file_descriptor()]).SerializeToString()


@cache
def can_frame_message_class() -> type:
    from google.protobuf import descriptor_pool, message_factory

    pool = descriptor_pool.DescriptorPool()
    pool.Add(_can_file_descriptor())
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(CAN_FRAME_SCHEMA_NAME))


#: bit flags of a frame's booleans, as :mod:`vehicle.can_columns` numbers them
CAN_EXTENDED, CAN_FD, CAN_BRS, CAN_ESI, CAN_ERROR_FRAME, CAN_REMOTE = 1, 2, 4, 8, 16, 32
_CAN_AFTER_DATA = ((CAN_FD, b"\x28\x01"), (CAN_BRS, b"\x30\x01"), (CAN_ESI, b"\x38\x01"),
                   (CAN_ERROR_FRAME, b"\x40\x01"), (CAN_REMOTE, b"\x48\x01"))
_CAN_PARTS: dict[tuple[int, int, int, int], tuple[bytes, bytes]] = {}
_TS_HIGH: dict[int, bytes] = {}


def varint(value: int) -> bytes:
    """Protobuf base-128 varint of a non-negative integer."""
    out = bytearray()
    while value > 0x7F:
        out.append(value & 0x7F | 0x80)
        value >>= 7
    out.append(value)
    return bytes(out)


def can_frame_parts(arbitration_id: int, flags: int, dlc: int, length: int
                    ) -> tuple[bytes, bytes]:
    """The ``trasse.CanFrame`` bytes before and after the payload of a frame of this shape
    (fields 1-4 without the payload itself, then fields 5-9); cached, since a bus has few
    shapes. proto3 omits zero/false/empty fields and upb writes fields in number order."""
    key = (arbitration_id, flags, dlc, length)
    parts = _CAN_PARTS.get(key)
    if parts is None:
        head = b"\x08" + varint(arbitration_id) if arbitration_id else b""
        if flags & CAN_EXTENDED:
            head += b"\x10\x01"
        if dlc:
            head += b"\x18" + varint(dlc)
        if length:
            head += b"\x22" + varint(length)
        tail = b"".join(field for bit, field in _CAN_AFTER_DATA if flags & bit)
        parts = (head, tail)
        if len(_CAN_PARTS) < 65536:  # a flood of distinct ids must not grow it forever
            _CAN_PARTS[key] = parts
    return parts


def source_time_field(source_ts_ns: int) -> bytes:
    """Field 10 (``source_time_ns``) of a CAN frame, empty for 0.

    Nanosecond times are 9-byte varints whose upper five bytes change every 2**28 ns
    (0.27 s): those are cached, the lower four are one integer spread 7 bits a byte.
    """
    high = source_ts_ns >> 28
    if not high:
        return b"\x50" + varint(source_ts_ns) if source_ts_ns else b""
    upper = _TS_HIGH.get(high)
    if upper is None:
        if len(_TS_HIGH) > 64:
            _TS_HIGH.clear()
        upper = _TS_HIGH[high] = varint(high)
    low = source_ts_ns & 0xFFFFFFF
    spread = (low & 0x7F | low << 1 & 0x7F00 | low << 2 & 0x7F0000 | low << 3 & 0x7F000000
              | 0x80808080)
    return b"\x50" + spread.to_bytes(4, "little") + upper


def encode_can_fields(arbitration_id: int, data: bytes, flags: int, dlc: int,
                      source_ts_ns: int) -> bytes:
    """``trasse.CanFrame`` protobuf bytes, exactly as ``SerializeToString`` writes them.

    Written by hand because building a protobuf message object per frame cost more than the
    rest of the logger's per-frame work (measured in ``benchmarks/README.md``); the tests
    compare the bytes with the protobuf library's on many random frames.
    """
    head, tail = can_frame_parts(arbitration_id, flags, dlc, len(data))
    return head + data + tail + source_time_field(source_ts_ns)


def can_frame_flags(frame: CanFrame) -> int:
    return ((CAN_EXTENDED if frame.is_extended else 0) | (CAN_FD if frame.is_fd else 0)
            | (CAN_BRS if frame.bitrate_switch else 0)
            | (CAN_ESI if frame.error_state_indicator else 0)
            | (CAN_ERROR_FRAME if frame.is_error_frame else 0)
            | (CAN_REMOTE if frame.is_remote else 0))


def encode_can_frame(frame: CanFrame) -> bytes:
    return encode_can_fields(frame.arbitration_id, frame.data, can_frame_flags(frame),
                             frame.length, frame.source_ts_ns or 0)


def encode_can_frame_protobuf(frame: CanFrame) -> bytes:
    """The same bytes through the protobuf library (the reference the tests compare with)."""
    msg = can_frame_message_class()(
        id=frame.arbitration_id,
        extended=frame.is_extended,
        dlc=frame.length,
        data=frame.data,
        fd=frame.is_fd,
        bitrate_switch=frame.bitrate_switch,
        error_state_indicator=frame.error_state_indicator,
        error_frame=frame.is_error_frame,
        remote=frame.is_remote,
        source_time_ns=frame.source_ts_ns or 0,
    )
    return msg.SerializeToString()


def decode_can_frame(data: bytes, t_ns: int, bus: str) -> CanFrame:
    """The one ``trasse.CanFrame`` decoder: ``vehicle/_canwire.c`` (the reader's hot loops use
    the same C code on whole chunks).

    Payloads the C decoder calls unusual (unknown fields, other wire types, truncation: all
    that proto3 allows and trasse's writer never writes) are parsed by the generated protobuf
    class and re-serialized without unknown fields, which gives the canonical bytes the C
    decoder reads; garbage raises :class:`UndecodablePayload`.
    """
    frame = _canwire.decode_frame(data, t_ns, bus)
    if frame is not None:
        return frame
    from google.protobuf.message import DecodeError

    try:
        msg = can_frame_message_class().FromString(data)
    except DecodeError as exc:
        raise UndecodablePayload(f"not a {CAN_FRAME_SCHEMA_NAME}: {exc}") from None
    msg.DiscardUnknownFields()
    frame = _canwire.decode_frame(msg.SerializeToString(), t_ns, bus)
    if frame is None:  # cannot happen for what the protobuf library writes
        raise UndecodablePayload(f"not a canonical {CAN_FRAME_SCHEMA_NAME}")
    return frame


# --------------------------------------------------------------------------- JSON schemas


def _object(title: str, properties: dict[str, Any], required: list[str]) -> dict[str, Any]:
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "type": "object",
        "properties": properties,
        "required": required,
    }


_NUM = {"type": "number"}
_INT = {"type": "integer"}
_STR = {"type": "string"}
_BOOL = {"type": "boolean"}
_OPT_NUM = {"type": ["number", "null"]}
_OPT_INT = {"type": ["integer", "null"]}
_OPT_STR = {"type": ["string", "null"]}

JSON_SCHEMAS: dict[str, dict[str, Any]] = {
    "trasse.NmeaSentence": _object(
        "trasse.NmeaSentence", {"text": _STR | {"description": "sentence without CR/LF"}},
        ["text"],
    ),
    "trasse.CanSignals": _object(
        "trasse.CanSignals",
        {"id": _INT, "message": _STR, "signals": {"type": "object"}},
        ["id", "message", "signals"],
    ),
    # Foxglove's well-known schema (foxglove/schemas LocationFix) plus the receiver's quality.
    "trasse.VehicleSignals": _object(
        "trasse.VehicleSignals",
        {"message": _STR | {"description": "the source's message name, e.g. GVVEHSP"},
         "signals": {"type": "object", "additionalProperties": _OPT_NUM,
                     "description": "name_unit -> value, see VEHICLE_SIGNAL_UNITS"}},
        ["message", "signals"],
    ),
    "foxglove.LocationFix": _object(
        "foxglove.LocationFix",
        {
            "timestamp": {
                "type": "object",
                "properties": {"sec": _INT, "nsec": _INT},
                "description": "fix time (GNSS UTC when the date is known, else host time)",
            },
            "frame_id": _STR,
            "latitude": _NUM,
            "longitude": _NUM,
            "altitude": _NUM,
            "position_covariance": {"type": "array", "items": _NUM, "minItems": 9,
                                    "maxItems": 9},
            "position_covariance_type": {"type": "integer", "minimum": 0, "maximum": 3},
            "heading": _NUM | {"description": "radians clockwise from north"},
            "velocity": {"type": "object", "properties": {"x": _NUM, "y": _NUM, "z": _NUM},
                         "required": ["x", "y", "z"], "description": "ENU m/s"},
            "color": {"type": "object", "properties": {c: _NUM for c in "rgba"},
                      "required": list("rgba")},
            "metadata": {"type": "array", "items": {
                "type": "object", "properties": {"key": _STR, "value": _STR},
                "required": ["key", "value"]}},
            "gnss": {
                "type": "object",
                "description": "trasse: receiver quality fields (GGA/RMC/VTG/GSA)",
                "properties": {
                    "quality": _INT, "quality_name": _STR, "satellites": _OPT_INT,
                    "hdop": _OPT_NUM, "correction_age_s": _OPT_NUM, "station_id": _OPT_STR,
                    "speed_mps": _OPT_NUM, "course_deg": _OPT_NUM, "utc_ns": _OPT_INT,
                    "utc_has_date": _BOOL, "altitude_m": _OPT_NUM, "mode": _OPT_INT,
                },
            },
        },
        ["timestamp", "frame_id", "latitude", "longitude", "altitude",
         "position_covariance", "position_covariance_type"],
    ),
    "foxglove.GeoJSON": _object(
        "foxglove.GeoJSON", {"geojson": _STR | {"description": "GeoJSON as a UTF-8 string"}},
        ["geojson"]),
    "trasse.Diagnostic": _object(
        "trasse.Diagnostic",
        {"source": _STR, "kind": _STR, "message": _STR, "detail": {"type": "object"}},
        ["source", "kind", "message"],
    ),
    "trasse.TruthPose": _object(
        "trasse.TruthPose",
        {"t_ns": _INT, "lat": _NUM, "lon": _NUM, "heading_deg": _NUM, "speed_mps": _NUM,
         "way_id": _INT, "s_m": _NUM},
        ["t_ns", "lat", "lon", "heading_deg", "speed_mps", "way_id", "s_m"],
    ),
    "trasse.TruthRoute": _object(
        "trasse.TruthRoute",
        {"edges": {"type": "array", "items": _INT}, "ways": {"type": "array", "items": _INT},
         "map": _STR},
        ["edges"],
    ),
    "trasse.MatchedPosition": _object(
        "trasse.MatchedPosition",
        {"t_ns": _INT, "lat": _NUM, "lon": _NUM, "way_id": _OPT_INT, "s_m": _NUM,
         "along_sigma_m": _NUM, "method": _STR, "p": _NUM, "confidence": _NUM,
         "decided": _BOOL, "edge_id": _OPT_INT, "heading_deg": _OPT_NUM,
         "alternatives": _INT},
        ["t_ns", "lat", "lon", "s_m", "along_sigma_m", "method", "p", "confidence", "decided"],
    ),
}

#: topic kind -> schema name
SCHEMA_OF_KIND = {
    "can": CAN_FRAME_SCHEMA_NAME,
    "can_signals": "trasse.CanSignals",
    "nmea": "trasse.NmeaSentence",
    "fix": "foxglove.LocationFix",
    "diagnostic": "trasse.Diagnostic",
    "truth_pose": "trasse.TruthPose",
    "truth_route": "trasse.TruthRoute",
    "match": "trasse.MatchedPosition",
    "vehicle_signals": "trasse.VehicleSignals",
    "location_fix": "foxglove.LocationFix",
    "geojson": "foxglove.GeoJSON",
}


_JSON_TYPES: dict[str, type | tuple[type, ...]] = {
    "number": (int, float), "integer": int, "string": str, "boolean": bool, "object": dict,
    "array": list, "null": type(None)}


def _json_type_ok(value: object, types: tuple[str, ...]) -> bool:
    for t in types:
        if isinstance(value, bool) and t in ("number", "integer"):
            continue  # JSON true is not a number, although Python's bool is an int
        if isinstance(value, _JSON_TYPES[t]):
            return True
    return False


def check_json(schema: dict[str, Any], value: object, where: str = "payload") -> None:
    """Raise :class:`UndecodablePayload` unless ``value`` has the types, required keys and
    item types of ``schema`` (one of :data:`JSON_SCHEMAS` or a part of one).

    Only the keywords the layout's schemas use (``type``, ``properties``, ``required``,
    ``additionalProperties``, ``items``), checked by hand: a full JSON Schema validator costs
    tens of microseconds per message on the replay path, this a few."""
    t = schema.get("type")
    if t is not None:
        types = (t,) if isinstance(t, str) else tuple(t)
        if not _json_type_ok(value, types):
            raise UndecodablePayload(f"{where}: expected {' or '.join(types)}, found "
                                     f"{type(value).__name__}")
    if isinstance(value, dict):
        for key in schema.get("required", ()):
            if key not in value:
                raise UndecodablePayload(f"{where}: {key!r} missing")
        props = schema.get("properties", {})
        extra = schema.get("additionalProperties")
        for key, v in value.items():
            sub = props.get(key, extra)
            if isinstance(sub, dict):
                check_json(sub, v, f"{where}.{key}")
    elif isinstance(value, list) and "items" in schema:
        for k, v in enumerate(value):
            check_json(schema["items"], v, f"{where}[{k}]")


def check_payload(kind: str, obj: object) -> None:
    """Check a decoded JSON message of a layout topic kind (see :func:`topic_kind`) against
    its schema; kinds without a JSON schema pass."""
    name = SCHEMA_OF_KIND.get(kind)
    if name in JSON_SCHEMAS:
        check_json(JSON_SCHEMAS[name], obj, name)


@cache
def json_schema_data(name: str) -> bytes:
    return json.dumps(JSON_SCHEMAS[name], separators=(",", ":")).encode()


def encode_json(obj: dict[str, Any]) -> bytes:
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()


# --------------------------------------------------------------------------- record <-> JSON

# Approximate user-equivalent range error [m] per fix quality, for the covariance Foxglove
# draws; HDOP × UERE is the textbook horizontal σ.
_UERE_M = {FixQuality.GPS: 5.0, FixQuality.DGPS: 1.5, FixQuality.PPS: 1.5,
           FixQuality.RTK_FIXED: 0.02, FixQuality.RTK_FLOAT: 0.3}


def _finite_or_none(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else x


def fix_to_json(fix: GnssFix) -> dict[str, Any]:
    stamp_ns = fix.utc_ns if fix.utc_ns is not None and fix.utc_has_date else fix.t_ns
    uere = _UERE_M.get(fix.quality)
    if uere is not None and fix.hdop is not None and math.isfinite(fix.hdop):
        var = (fix.hdop * uere) ** 2
        cov, cov_type = [var, 0.0, 0.0, 0.0, var, 0.0, 0.0, 0.0, 4.0 * var], 1
    else:
        cov, cov_type = [0.0] * 9, 0
    return {
        "timestamp": {"sec": stamp_ns // 1_000_000_000, "nsec": stamp_ns % 1_000_000_000},
        "frame_id": fix.port,
        "latitude": fix.lat,
        "longitude": fix.lon,
        "altitude": _finite_or_none(fix.altitude_m) or 0.0,
        "position_covariance": cov,
        "position_covariance_type": cov_type,
        "gnss": {
            "quality": int(fix.quality),
            "quality_name": fix.quality.name,
            "satellites": fix.satellites,
            "hdop": _finite_or_none(fix.hdop),
            "correction_age_s": _finite_or_none(fix.correction_age_s),
            "station_id": fix.station_id,
            "speed_mps": _finite_or_none(fix.speed_mps),
            "course_deg": _finite_or_none(fix.course_deg),
            "utc_ns": fix.utc_ns,
            "utc_has_date": fix.utc_has_date,
            "altitude_m": _finite_or_none(fix.altitude_m),
            "mode": fix.mode,
        },
    }


#: FixQuality by value without the enum's lookup call (a fix every 0.1 s at 10 Hz)
_QUALITY_BY_VALUE = {int(q): q for q in FixQuality}


#: the receiver fields of a fix: name -> the JSON types its value may have
_GNSS_TYPES = {key: (sub["type"],) if isinstance(sub["type"], str) else tuple(sub["type"])
               for key, sub in
               JSON_SCHEMAS["foxglove.LocationFix"]["properties"]["gnss"]["properties"].items()}
_PYTHON_TYPES = {"number": (int, float), "integer": (int,), "string": (str,),
                 "boolean": (bool,), "null": (type(None),)}
#: the same as exact Python types (``type(v) in``: a bool is no number, and it is a quarter of
#: the cost of isinstance checks on the replay path, a fix every 0.1 s at 10 Hz)
_GNSS_PYTHON_TYPES = {key: frozenset(t for name in types for t in _PYTHON_TYPES[name])
                      for key, types in _GNSS_TYPES.items()}
_NUMBER_TYPES = frozenset((int, float))


def _coordinate(obj: dict[str, Any], key: str) -> float:
    value = obj[key]
    if type(value) not in _NUMBER_TYPES or not math.isfinite(value):
        raise UndecodablePayload(f"foxglove.LocationFix.{key}: not a finite number: "
                                 f"{value!r:.40}")
    return value


def fix_from_json(obj: dict[str, Any], t_ns: int) -> GnssFix:
    """A fix from its ``foxglove.LocationFix`` JSON; :class:`UndecodablePayload` for anything
    that is not one (foreign or corrupt messages: skipped and counted by the readers)."""
    if not isinstance(obj, dict):
        raise UndecodablePayload(f"foxglove.LocationFix: expected object, found "
                                 f"{type(obj).__name__}")
    try:
        lat, lon = _coordinate(obj, "latitude"), _coordinate(obj, "longitude")
    except KeyError as exc:
        raise UndecodablePayload(f"foxglove.LocationFix: {exc} missing") from None
    g = obj.get("gnss", {})
    if not isinstance(g, dict):
        raise UndecodablePayload(f"foxglove.LocationFix.gnss: expected object, found "
                                 f"{type(g).__name__}")
    allowed = _GNSS_PYTHON_TYPES
    for key, value in g.items():
        if key in allowed and type(value) not in allowed[key]:
            raise UndecodablePayload(f"foxglove.LocationFix.gnss.{key}: expected "
                                     f"{' or '.join(_GNSS_TYPES[key])}, found "
                                     f"{type(value).__name__}")
    frame_id = obj.get("frame_id", "")
    if type(frame_id) is not str:
        raise UndecodablePayload("foxglove.LocationFix.frame_id: expected string")
    value = g.get("quality", 1)
    try:
        quality = _QUALITY_BY_VALUE[value] if value in _QUALITY_BY_VALUE else FixQuality(value)
    except ValueError:
        raise UndecodablePayload(f"foxglove.LocationFix.gnss.quality: unknown fix quality "
                                 f"{value!r}") from None
    # positional: GnssFix's field order (keywords cost a third of the decode)
    return GnssFix(t_ns, frame_id, lat, lon,
                   quality, g.get("utc_ns"),
                   g.get("utc_has_date", False), g.get("altitude_m"), g.get("satellites"),
                   g.get("hdop"), g.get("correction_age_s"), g.get("station_id"),
                   g.get("speed_mps"), g.get("course_deg"), g.get("mode"))


def diagnostic_to_json(d: Diagnostic) -> dict[str, Any]:
    return {"source": d.source, "kind": d.kind, "message": d.message, "detail": d.detail}


def diagnostic_from_json(obj: dict[str, Any], t_ns: int) -> Diagnostic:
    check_payload("diagnostic", obj)
    return Diagnostic(t_ns, obj["source"], obj["kind"], obj["message"], obj.get("detail", {}))


def truth_pose_to_json(pose: TruthPose) -> dict[str, Any]:
    return asdict(pose)


def _from_json(cls: type, kind: str, obj: dict[str, Any]) -> Any:
    check_payload(kind, obj)
    try:
        return cls(**obj)
    except TypeError as exc:  # a key the record does not have
        raise UndecodablePayload(f"{SCHEMA_OF_KIND[kind]}: {exc}") from None


def truth_pose_from_json(obj: dict[str, Any], t_ns: int) -> TruthPose:
    return _from_json(TruthPose, "truth_pose", obj)


def match_to_json(m: MatchedPosition) -> dict[str, Any]:
    return asdict(m)


def match_from_json(obj: dict[str, Any], t_ns: int) -> MatchedPosition:
    return _from_json(MatchedPosition, "match", obj)


def nmea_from_json(obj: dict[str, Any], t_ns: int, port: str) -> NmeaSentence:
    check_payload("nmea", obj)
    return NmeaSentence(t_ns, port, obj["text"])

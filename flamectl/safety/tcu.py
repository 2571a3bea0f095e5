"""The ``flamectl-tcu`` protocol now lives in the formats layer, :mod:`flamectl.io.tcu_protocol`
(the hardware backends speak it too, and hardware must not import safety); re-exported here."""

from flamectl.io.tcu_protocol import (
    DEFAULT_TIMEOUT_MS,
    MAX_LINE,
    MAX_TIMEOUT_MS,
    MIN_TIMEOUT_MS,
    PROTOCOL,
    SENSORS,
    ProtocolError,
    TcuUnit,
    UnitEvent,
    crc16,
    decode,
    encode,
    parse_fields,
)

__all__ = [
    "DEFAULT_TIMEOUT_MS",
    "MAX_LINE",
    "MAX_TIMEOUT_MS",
    "MIN_TIMEOUT_MS",
    "PROTOCOL",
    "SENSORS",
    "ProtocolError",
    "TcuUnit",
    "UnitEvent",
    "crc16",
    "decode",
    "encode",
    "parse_fields",
]

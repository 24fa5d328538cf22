"""CRC-8/SAE-J1850, the checksum that protects every vehicle-interface frame.

Parameters (Rocksoft/Williams model, as catalogued by reveng): width 8,
poly 0x1D, init 0xFF, refin false, refout false, xorout 0xFF, check 0x4B
(the CRC of ASCII ``"123456789"``). This is the variant AUTOSAR E2E profile 1
uses; it differs from the "CRC-8/SAE-J1850-ZERO" variant (init 0, xorout 0).

Which bytes of a frame go into the CRC is the codec's business, see
:mod:`planning_common.vehicle_interface.codec`.
"""

from __future__ import annotations

POLY = 0x1D
INIT = 0xFF
XOROUT = 0xFF


def _build_table() -> tuple[int, ...]:
    # The table holds, for every byte value, the register after shifting that
    # value through the polynomial eight times (MSB first, no reflection).
    table = []
    for byte in range(256):
        reg = byte
        for _ in range(8):
            reg = ((reg << 1) ^ POLY) & 0xFF if reg & 0x80 else (reg << 1) & 0xFF
        table.append(reg)
    return tuple(table)


_TABLE = _build_table()


def crc8_sae_j1850(data: bytes | bytearray | memoryview) -> int:
    """Return the CRC-8/SAE-J1850 of ``data`` as an int in 0..255."""
    reg = INIT
    for byte in bytes(data):
        reg = _TABLE[reg ^ byte]
    return reg ^ XOROUT

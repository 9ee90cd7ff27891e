"""A CRC for MCAP metadata records, which the format leaves unprotected (chunks and attachments carry one).

Readers that do not know the key show it as one more entry; footprobe's reader checks it and refuses a
record whose values changed on disk.
"""

from __future__ import annotations

import json
import zlib
from collections.abc import Mapping

CRC_KEY = "footprobe.crc32"


def metadata_crc(name: str, data: Mapping[str, str]) -> str:
    body = json.dumps([name, sorted((k, v) for k, v in data.items() if k != CRC_KEY)], ensure_ascii=False)
    return f"{zlib.crc32(body.encode()):08x}"


def with_crc(name: str, data: Mapping[str, str]) -> dict[str, str]:
    return dict(data) | {CRC_KEY: metadata_crc(name, data)}


def crc_matches(name: str, data: Mapping[str, str]) -> bool:
    """True when the record carries no CRC (older logs, other writers) or its CRC matches."""
    return CRC_KEY not in data or data[CRC_KEY] == metadata_crc(name, data)

#!/usr/bin/env python3
"""Writes a ULog file with only the data messages of the named topics: every other message
(header, flag bits, formats, subscriptions, info, parameters, logged strings, sync, dropouts)
and every kept data message is copied byte for byte, in order.

    python3 filter_ulog.py IN.ulg OUT.ulg topic [topic ...]
"""
import struct
import sys

src, dst, topics = sys.argv[1], sys.argv[2], set(sys.argv[3:])
b = open(src, "rb").read()
assert b[:7] == b"ULog\x01\x12\x35", "not a ULog file"
out = bytearray(b[:16])
names = {}
off, kept, dropped = 16, 0, 0
while off + 3 <= len(b):
    size, kind = struct.unpack_from("<HB", b, off)
    end = off + 3 + size
    if end > len(b):
        break
    payload = b[off + 3 : end]
    if kind == ord("A"):
        names[struct.unpack_from("<H", payload, 1)[0]] = payload[3:].decode()
    if kind == ord("D") and names.get(struct.unpack_from("<H", payload, 0)[0]) not in topics:
        dropped += 1
    else:
        out += b[off:end]
        kept += 1
    off = end
open(dst, "wb").write(out)
print(f"{dst}: {len(out)} bytes, {kept} messages kept, {dropped} data messages of other topics left out")

"""A small MCAP whose one zstd chunk really decompresses to 1 GiB of zeros (record opcode 0,
length 0, repeated): the reader's memory and time follow the decompressed size, not the file
size. Written to fixtures/fuzz-regressions/pending/mcap_zstd_bomb_1gib.mcap (issue 9).

    python3 tools/make_mcap_zstd_bomb.py
"""
import os
import struct

import zstandard

MAGIC = b"\x89MCAP0\r\n"
SIZE = 1 << 30


def record(op, body):
    return bytes([op]) + struct.pack("<Q", len(body)) + body


def string(s):
    return struct.pack("<I", len(s)) + s.encode()


def main():
    cctx = zstandard.ZstdCompressor(level=19)
    chunk_size = 1 << 20
    out = bytearray()
    with cctx.stream_writer(_Sink(out), size=SIZE, closefd=False) as w:
        zeros = bytes(chunk_size)
        for _ in range(SIZE // chunk_size):
            w.write(zeros)
    body = struct.pack("<QQQI", 0, 0, SIZE, 0) + string("zstd") + struct.pack("<Q", len(out)) + bytes(out)
    data = MAGIC + record(0x01, string("ros2") + string("bomb")) + record(0x06, body)
    data += record(0x02, bytes(20)) + MAGIC
    path = os.path.join(os.path.dirname(__file__), "..", "fixtures", "fuzz-regressions", "pending",
                        "mcap_zstd_bomb_1gib.mcap")
    with open(path, "wb") as f:
        f.write(data)
    print(path, len(data), "bytes")


class _Sink:
    def __init__(self, buf):
        self.buf = buf

    def write(self, b):
        self.buf.extend(b)
        return len(b)


if __name__ == "__main__":
    main()

"""Crafted torch checkpoints (and one JPEG header) for tests/bounds_untrusted.rs (issue 9): each one claims sizes
its bytes do not hold. Written to fixtures/fuzz-regressions/bounds/. Needs torch (for the
class names pickled as globals, exactly as torch.save writes them); the pickles are built by
hand so that they can lie.

    python3 tools/make_bounds_fixtures.py
"""
import collections
import io
import os
import pickle
import struct
import zipfile

import torch

OUT = os.path.join(os.path.dirname(__file__), "..", "fixtures", "fuzz-regressions", "bounds")


class Storage:
    """A storage reference: pickled as torch's persistent id with a claimed element count."""

    def __init__(self, key, numel):
        self.key = key
        self.numel = numel


class Tensor:
    """A tensor record: `_rebuild_tensor_v2(storage, offset, size, stride, ...)`."""

    def __init__(self, storage, offset, size, stride):
        self.args = (storage, offset, tuple(size), tuple(stride), False, collections.OrderedDict())

    def __reduce__(self):
        return (torch._utils._rebuild_tensor_v2, self.args)


class TorchPickler(pickle.Pickler):
    def persistent_id(self, obj):
        if isinstance(obj, Storage):
            return ("storage", torch.FloatStorage, obj.key, "cpu", obj.numel)
        return None


def archive(state, storages, compress_pickle=False):
    """A torch zip archive (`archive/` prefix) holding `state` and the raw storages."""
    buf = io.BytesIO()
    pkl = io.BytesIO()
    TorchPickler(pkl, protocol=2).dump(state)
    with zipfile.ZipFile(buf, "w") as z:
        method = zipfile.ZIP_DEFLATED if compress_pickle else zipfile.ZIP_STORED
        z.writestr("archive/data.pkl", pkl.getvalue(), compress_type=method)
        z.writestr("archive/byteorder", "little")
        for key, data in storages.items():
            z.writestr(f"archive/data/{key}", data)
        z.writestr("archive/version", "3\n")
    return buf.getvalue()


def declare_size(zip_bytes, name, size):
    """Rewrites the uncompressed size of entry `name` in its local and central headers."""
    b = bytearray(zip_bytes)
    encoded = name.encode()
    for sig, size_at, name_len_at, name_at in ((b"PK\x03\x04", 22, 26, 30), (b"PK\x01\x02", 24, 28, 46)):
        at = 0
        while (at := b.find(sig, at)) >= 0:
            n = struct.unpack_from("<H", b, at + name_len_at)[0]
            if bytes(b[at + name_at:at + name_at + n]) == encoded:
                struct.pack_into("<I", b, at + size_at, size)
            at += 4
    return bytes(b)


def jpeg_claiming(width, height):
    """A real 8x8 baseline JPEG whose SOF0 frame header is rewritten to `width` x `height`."""
    from PIL import Image

    buf = io.BytesIO()
    Image.new("RGB", (8, 8), (90, 120, 200)).save(buf, "JPEG", quality=90)
    b = bytearray(buf.getvalue())
    sof = b.find(b"\xff\xc0")
    struct.pack_into(">HH", b, sof + 5, height, width)
    return bytes(b)


def main():
    os.makedirs(OUT, exist_ok=True)
    four = struct.pack("<4f", 1, 2, 3, 4)
    files = {
        # The persistent id claims 10^12 elements; the record holds 4.
        "storage_1e12.pth": archive(
            {"w": Tensor(Storage("0", 10**12), 0, [10**6, 10**6], [10**6, 1])}, {"0": four}
        ),
        # A 4-element storage; the tensor's size and stride reach 10^12 elements into it.
        "size_past_storage.pth": archive(
            {"w": Tensor(Storage("0", 4), 0, [10**6, 10**6], [10**6, 1])}, {"0": four}
        ),
        # data.pkl (deflated) declares 4 GiB - 16 bytes uncompressed.
        "zip_entry_4gib.pth": declare_size(
            archive({"w": Tensor(Storage("0", 4), 0, [4], [1])}, {"0": four}, compress_pickle=True),
            "archive/data.pkl",
            0xFFFF_FFF0,
        ),
    }
    files["jpeg_65500x65500.jpg"] = jpeg_claiming(65500, 65500)
    for name, data in files.items():
        with open(os.path.join(OUT, name), "wb") as f:
            f.write(data)
        print(name, len(data), "bytes")


if __name__ == "__main__":
    main()

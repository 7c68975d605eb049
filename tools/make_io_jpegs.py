"""Small JPEGs for crates/io/tests/images.rs: a progressive one and a baseline one whose EXIF
(orientation 3) carries a JPEG thumbnail with its own end-of-image marker. Deterministic.
Needs Pillow and numpy. Run: python3 tools/make_io_jpegs.py"""
import io
import pathlib
import struct

import numpy as np
from PIL import Image

out = pathlib.Path(__file__).resolve().parent.parent / "crates/io/tests/data"
out.mkdir(parents=True, exist_ok=True)
y, x = np.mgrid[0:30, 0:40]
rgb = np.stack([x * 6, y * 8, (x + y) * 3], axis=-1).astype(np.uint8)
image = Image.fromarray(rgb)
image.save(out / "progressive_40x30.jpg", quality=90, progressive=True)

thumb = io.BytesIO()
image.resize((8, 6)).save(thumb, format="JPEG", quality=80)
thumb = thumb.getvalue()
# EXIF by hand (little-endian TIFF): IFD0 = orientation 3, IFD1 = the thumbnail's offset
# and length, then the thumbnail JPEG itself (its own SOI ... EOI inside APP1).
ifd0 = 8
ifd1 = ifd0 + 2 + 12 + 4
data = ifd1 + 2 + 2 * 12 + 4
entry = lambda tag, typ, count, value: struct.pack("<HHII", tag, typ, count, value)
tiff = b"II*\x00" + struct.pack("<I", ifd0)
tiff += struct.pack("<H", 1) + struct.pack("<HHIHH", 0x0112, 3, 1, 3, 0) + struct.pack("<I", ifd1)
tiff += struct.pack("<H", 2) + entry(0x0201, 4, 1, data) + entry(0x0202, 4, 1, len(thumb)) + struct.pack("<I", 0)
tiff += thumb
app1 = b"Exif\x00\x00" + tiff
main = io.BytesIO()
image.save(main, format="JPEG", quality=90)
main = main.getvalue()
segment = b"\xff\xe1" + struct.pack(">H", len(app1) + 2) + app1
(out / "exif3_thumb_40x30.jpg").write_bytes(main[:2] + segment + main[2:])

#!/usr/bin/env python3
"""Generate fixtures/eval/sparsify: test images and OpenCV's Shi-Tomasi corners for them.

Usage: pip install numpy opencv-python-headless; python3 tools/make_eval_fixtures.py

Writes fixtures/eval/images/*.png (written by a tiny PNG encoder below, so that every PNG
colour type and bit depth can be produced, including palette and grey+alpha), the grey
image OpenCV derives from each (`cvtColor(imread(path, IMREAD_COLOR), COLOR_BGR2GRAY)`) as
binary PGM (`<stem>.grey.pgm`), and fixtures/eval/corners.json with the corner lists of
`goodFeaturesToTrack(grey, maxCorners, qualityLevel, minDistance, blockSize=3,
useHarrisDetector=False)` for several parameter sets, and for a few images the raw
`cornerMinEigenVal(grey, 3, 3)` map (`<stem>.eig.f32`, little-endian f32, row-major).

The checkerboard image has many exactly tied responses: it pins OpenCV's tie order.
"""
import json
import os
import struct
import zlib

import cv2
import numpy as np

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "fixtures", "eval")
IMAGES = os.path.join(ROOT, "images")

PARAMS = [
    # (max_corners, quality, min_distance): the CLI defaults first.
    (100, 0.01, 10.0),
    (0, 0.01, 0.0),
    (25, 0.05, 3.0),
    (1000, 0.001, 1.5),
    (7, 0.3, 0.5),
    (40, 0.02, 2.5),
]

# Images whose cornerMinEigenVal map is stored (raw little-endian f32, row-major).
EIG_MAPS = {"tex_rgb", "grey_alpha", "palette"}


def write_png(path, arr, colour_type, bit_depth, palette=None):
    """Encode `arr` (H x W or H x W x C) as a PNG of the given colour type and bit depth."""
    h, w = arr.shape[:2]
    if bit_depth == 16:
        raw_rows = [arr[y].astype(">u2").tobytes() for y in range(h)]
    else:
        raw_rows = [arr[y].astype(np.uint8).tobytes() for y in range(h)]
    raw = b"".join(b"\x00" + r for r in raw_rows)

    def chunk(kind, data):
        body = kind + data
        return struct.pack(">I", len(data)) + body + struct.pack(">I", zlib.crc32(body) & 0xFFFFFFFF)

    out = b"\x89PNG\r\n\x1a\n"
    out += chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, bit_depth, colour_type, 0, 0, 0))
    if palette is not None:
        out += chunk(b"PLTE", bytes(palette.astype(np.uint8).reshape(-1)))
    out += chunk(b"IDAT", zlib.compress(raw, 9))
    out += chunk(b"IEND", b"")
    with open(path, "wb") as f:
        f.write(out)


def texture(rng, h, w, blur):
    noise = rng.integers(0, 256, (h, w)).astype(np.uint8)
    return cv2.GaussianBlur(noise, (5, 5), blur).astype(np.float64)


def make_images(rng):
    imgs = {}
    h, w = 61, 97
    yy, xx = np.mgrid[0:h, 0:w]
    rgb = np.stack(
        [texture(rng, h, w, 1.0), 120 + 80 * np.sin(xx * 0.5) * np.cos(yy * 0.3), texture(rng, h, w, 2.0)], axis=2
    )
    imgs["tex_rgb"] = (np.clip(rgb, 0, 255).astype(np.uint8), 2, 8)

    h, w = 48, 64
    yy, xx = np.mgrid[0:h, 0:w]
    checker = np.where(((xx // 8) + (yy // 8)) % 2 == 1, 230, 20).astype(np.uint8)
    imgs["checker_grey"] = (checker, 0, 8)

    h, w = 120, 160
    base = np.stack([texture(rng, h, w, 1.5) * 0.3 + 60] * 3, axis=2)
    base[20:60, 30:80] = (200, 40, 90)
    base[70:110, 90:150] = (30, 180, 220)
    base[30:50, 110:140] = (250, 250, 10)
    alpha = rng.integers(0, 256, (h, w, 1))
    imgs["blocks_rgba"] = (np.concatenate([np.clip(base, 0, 255), alpha], axis=2).astype(np.uint8), 6, 8)

    h, w = 60, 80
    yy, xx = np.mgrid[0:h, 0:w]
    rgb16 = np.stack(
        [texture(rng, h, w, 1.0) * 257 + 100, 30000 + 20000 * np.sin(xx * 0.4 + yy * 0.2), texture(rng, h, w, 1.2) * 250],
        axis=2,
    )
    imgs["tex16_rgb"] = (np.clip(rgb16, 0, 65535).astype(np.uint16), 2, 16)

    h, w = 53, 71
    g16 = texture(rng, h, w, 1.3) * 256 + rng.integers(0, 256, (h, w))
    imgs["grey16"] = (np.clip(g16, 0, 65535).astype(np.uint16), 0, 16)

    h, w = 47, 66
    la = np.stack([texture(rng, h, w, 1.0), rng.integers(0, 256, (h, w))], axis=2)
    imgs["grey_alpha"] = (la.astype(np.uint8), 4, 8)

    h, w = 50, 75
    palette = rng.integers(0, 256, (16, 3))
    idx = (texture(rng, h, w, 2.0) / 16).astype(np.uint8)
    imgs["palette"] = ((idx, palette), 3, 8)
    return imgs


def corners(grey, max_corners, quality, min_distance):
    c = cv2.goodFeaturesToTrack(
        grey, max_corners, quality, min_distance, blockSize=3, useHarrisDetector=False
    )
    if c is None:
        return []
    pts = c.reshape(-1, 2)
    assert np.all(pts == np.round(pts)), "goodFeaturesToTrack returned non-integer corners"
    return [[int(u), int(v)] for u, v in pts]


def main():
    os.makedirs(IMAGES, exist_ok=True)
    rng = np.random.default_rng(20261214)
    entries = []
    for stem, (arr, colour_type, bit_depth) in make_images(rng).items():
        path = os.path.join(IMAGES, stem + ".png")
        if colour_type == 3:
            idx, palette = arr
            write_png(path, idx, 3, 8, palette=palette)
        else:
            write_png(path, arr, colour_type, bit_depth)
        grey = cv2.cvtColor(cv2.imread(path, cv2.IMREAD_COLOR), cv2.COLOR_BGR2GRAY)
        h, w = grey.shape
        with open(os.path.join(IMAGES, stem + ".grey.pgm"), "wb") as f:
            f.write(b"P5\n%d %d\n255\n" % (w, h) + grey.tobytes())
        eig_file = None
        if stem in EIG_MAPS:
            # cornerMinEigenVal bit for bit: pins the rounding of every step (FMA or not,
            # vector blocks and scalar tails), which the corner lists alone rarely expose.
            eig_file = stem + ".eig.f32"
            eig = cv2.cornerMinEigenVal(grey, 3, 3).astype("<f4")
            with open(os.path.join(IMAGES, eig_file), "wb") as f:
                f.write(eig.tobytes())
        runs = [
            {"max_corners": m, "quality": q, "min_distance": d, "corners": corners(grey, m, q, d)}
            for (m, q, d) in PARAMS
        ]
        entries.append({"image": stem + ".png", "grey": stem + ".grey.pgm", "width": w, "height": h, "eig": eig_file, "runs": runs})
        print(stem, w, h, [len(r["corners"]) for r in runs])
    doc = {
        "generator": "tools/make_eval_fixtures.py",
        "opencv": cv2.__version__,
        "numpy": np.__version__,
        "images": entries,
    }
    with open(os.path.join(ROOT, "corners.json"), "w") as f:
        json.dump(doc, f, indent=1)
        f.write("\n")


if __name__ == "__main__":
    main()

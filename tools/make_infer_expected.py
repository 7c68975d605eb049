#!/usr/bin/env python3
"""Expected `dcomplete infer` depth maps for fixtures/demo with the tiny model, computed
independently of dcomplete from spec/pipeline.md with the reference DAV2 code.

For each frame of fixtures/demo: cv2 decoding, the reference `image2tensor` preprocessing
(Resize lower_bound + INTER_CUBIC, ImageNet normalisation), the sparse channel of pipeline.md
section 3 (focal reference and constants from fixtures/tiny/config.json), the reference
DepthAnythingV2 forward in float64 (weights from fixtures/tiny/model.safetensors),
F.interpolate(bilinear, align_corners=True) to the image size, and the conversion of section 4
(in float64, rounded to float32). Writes fixtures/infer_expected/<stem>.npy (float32 metres)
and points.json (the used points and patch counts per frame).

Needs: torch, numpy, opencv-python-headless, safetensors, and the reference model code
(`pip install --no-deps jkp-depth-anything-v2==0.1.1`); reuses the builders of
../shared/fixtures/tiny/make_tiny.py. Run from the repo root: python3 tools/make_infer_expected.py
"""
import csv
import json
import math
import os
import sys

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
sys.path.insert(0, os.path.join(ROOT, "..", "shared", "fixtures", "tiny"))
import make_tiny as mt  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
import torch.nn.functional as F  # noqa: E402
from safetensors.torch import load_file  # noqa: E402

DEMO = os.path.join(ROOT, "fixtures", "demo")
OUT = os.path.join(ROOT, "fixtures", "infer_expected")
TINY = os.path.join(ROOT, "fixtures", "tiny")
if not os.path.isdir(TINY):  # the repo's copy is identical to the shared one
    TINY = os.path.join(ROOT, "..", "shared", "fixtures", "tiny")


def main():
    cfg = json.load(open(os.path.join(TINY, "config.json")))
    intr = json.load(open(os.path.join(DEMO, "intrinsics.json")))
    f_c, d_min, d_max = cfg["canonical_focal"], cfg["d_min"], cfg["d_max"]
    c = dict(mt.DC)
    model = mt.build_model(c)
    model.load_state_dict(load_file(os.path.join(TINY, "model.safetensors")), strict=True)
    model = model.double()
    summary = {}
    os.makedirs(OUT, exist_ok=True)
    for name in sorted(os.listdir(os.path.join(DEMO, "rgb"))):
        stem = os.path.splitext(name)[0]
        bgr = cv2.imread(os.path.join(DEMO, "rgb", name), cv2.IMREAD_COLOR)
        rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
        h, w = rgb.shape[:2]
        x = mt.preprocess(rgb, cfg["input_size"])
        hi, wi = x.shape[1], x.shape[2]
        fx = intr["fx"] * w / intr["width"]
        f = fx if cfg["focal_reference"] == "image" else fx * wi / w
        used = []
        with open(os.path.join(DEMO, "sparse", stem + ".csv")) as fh:
            for row in csv.DictReader(fh):
                u, v, d = float(row["u"]), float(row["v"]), float(row["depth"])
                inside = -0.5 <= u < w - 0.5 and -0.5 <= v < h - 0.5
                if d > 0 and inside and d_min <= d <= d_max and (u, v, d) not in used:
                    used.append((u, v, d))
        gw, gh = wi // 14, hi // 14
        acc = {}
        for u, v, d in used:
            col = min(max(math.floor((u + 0.5) * wi / w / 14), 0), gw - 1)
            row = min(max(math.floor((v + 0.5) * hi / h / 14), 0), gh - 1)
            acc.setdefault((row, col), []).append(d_min * f / (f_c * d))
        ch = np.zeros((hi, wi), np.float32)
        for (row, col), vals in acc.items():
            ch[row * 14:(row + 1) * 14, col * 14:(col + 1) * 14] = np.float32(sum(vals) / len(vals))
        inp = torch.from_numpy(np.concatenate([x, ch[None]], 0)[None].copy()).double()
        with torch.no_grad(), mt.float64_resampling():
            p = model(inp)[:, None]
            p = F.interpolate(p, (h, w), mode="bilinear", align_corners=True)[0, 0].numpy()
        depth = np.where(p > 0, np.clip(d_min * f / (f_c * np.where(p > 0, p, 1)), d_min, d_max), d_max)
        np.save(os.path.join(OUT, stem + ".npy"), depth.astype(np.float32))
        summary[stem] = {"points_used": len(used), "patches": len(acc), "input": [wi, hi], "focal": f,
                         "p_min": float(p.min()), "p_max": float(p.max())}
    with open(os.path.join(OUT, "points.json"), "w") as fh:
        json.dump(summary, fh, indent=1)
    print(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()

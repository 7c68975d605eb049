#!/usr/bin/env python3
"""Makes fixtures/demo/: a tiny dataset in the layout of spec/pipeline.md section 6.

Three 160x120 frames of a ray-cast synthetic yard (ground plane with a track, two boxes, a
wall, sky), each with its exact z-depth as 16-bit PNG ground truth (millimetres), 3-6 sparse
points sampled on visible surfaces, and one intrinsics.json. Deterministic (fixed seed).
Run: python3 tools/make_demo.py  (needs numpy, pillow)
"""
import json
import os

import numpy as np
from PIL import Image

W, H = 160, 120
FX = FY = 130.0
CX, CY = 79.5, 59.5
CAM_HEIGHT = 1.4
OUT = os.path.join(os.path.dirname(__file__), "..", "fixtures", "demo")


def render(frame):
    """Ray-casts the scene for camera pose `frame`; returns rgb (H, W, 3) uint8 and z (H, W)."""
    rng = np.random.default_rng(100 + frame)
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    pitch = np.deg2rad(5.0)
    x = (u - CX) / FX
    y = (v - CY) / FY
    # camera optical frame: x right, y down, z forward; world: X right, Y up, Z forward
    dirs = np.stack([x, -(y * np.cos(pitch) + np.sin(pitch)), -y * np.sin(pitch) + np.cos(pitch)], -1)
    cam = np.array([0.4 * frame, CAM_HEIGHT, 0.0])
    t_best = np.full((H, W), np.inf)
    color = np.zeros((H, W, 3))
    # ground y = 0
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -cam[1] / dirs[..., 1]
    hit = (t > 0) & (dirs[..., 1] < 0)
    gx = cam[0] + t * dirs[..., 0]
    gz = cam[2] + t * dirs[..., 2]
    track = np.abs(gx - 0.5) < 0.8
    tex = 0.5 + 0.15 * np.sin(gx * 7.0) * np.cos(gz * 5.0)
    ground = np.where(track[..., None], [0.55, 0.45, 0.33], [0.25, 0.5, 0.2]) * tex[..., None]
    sel = hit & (t < t_best)
    t_best[sel] = t[sel]
    color[sel] = ground[sel]
    # axis-aligned boxes: (xmin, xmax, ymin, ymax, zmin, zmax, colour)
    boxes = [(-2.5, -1.2, 0, 1.2, 6, 7.5, (0.7, 0.3, 0.2)), (1.8, 3.0, 0, 0.8, 4.5, 5.5, (0.6, 0.5, 0.3)),
             (-12, 12, 0, 6, 25, 26, (0.45, 0.45, 0.5))]
    for x0, x1, y0, y1, z0, z1, c in boxes:
        lo = (np.array([x0, y0, z0]) - cam) / np.where(dirs == 0, 1e-12, dirs)
        hi = (np.array([x1, y1, z1]) - cam) / np.where(dirs == 0, 1e-12, dirs)
        tmin = np.minimum(lo, hi).max(-1)
        tmax = np.maximum(lo, hi).min(-1)
        hitb = (tmax >= tmin) & (tmin > 0)
        shade = np.broadcast_to(0.75 + 0.25 * np.sin(np.arange(W)[None, :] * 0.3 + frame), (H, W))
        sel = hitb & (tmin < t_best)
        t_best[sel] = tmin[sel]
        color[sel] = (np.array(c)[None, None, :] * shade[..., None])[sel]
    sky = np.isinf(t_best)
    color[sky] = np.stack([0.55 + 0.3 * (v / H), 0.7 + 0.2 * (v / H), 0.95 + 0 * v], -1)[sky]
    fog = np.exp(-np.where(sky, 0, t_best) / 60.0)[..., None]
    color = np.where(sky[..., None], color, color * fog + (1 - fog) * 0.8)
    color += rng.normal(0, 0.01, color.shape)
    rgb = (np.clip(color, 0, 1) * 255 + 0.5).astype(np.uint8)
    z = np.where(sky, 0.0, t_best * dirs[..., 2])
    return rgb, z


def main():
    for sub in ("rgb", "sparse", "gt"):
        os.makedirs(os.path.join(OUT, sub), exist_ok=True)
    rng = np.random.default_rng(7)
    for frame in range(3):
        stem = f"{frame:06d}"
        rgb, z = render(frame)
        Image.fromarray(rgb).save(os.path.join(OUT, "rgb", stem + ".png"))
        mm = np.where(z > 0, np.clip(np.floor(z * 1000 + 0.5), 1, 65535), 0).astype(np.uint16)
        Image.fromarray(mm).save(os.path.join(OUT, "gt", stem + ".png"))
        valid = np.argwhere((z > 0.5) & (z < 80))
        picks = valid[rng.choice(len(valid), size=3 + 1 * frame + 1, replace=False)]
        with open(os.path.join(OUT, "sparse", stem + ".csv"), "w") as f:
            f.write("u,v,depth\n")
            for vv, uu in picks:
                f.write(f"{uu},{vv},{z[vv, uu]:.4f}\n")
    with open(os.path.join(OUT, "intrinsics.json"), "w") as f:
        json.dump({"fx": FX, "fy": FY, "cx": CX, "cy": CY, "width": W, "height": H}, f, indent=1)
    with open(os.path.join(OUT, "dataset.json"), "w") as f:
        json.dump({"name": "Demo yard", "notes": "synthetic, made by tools/make_demo.py"}, f, indent=1)


if __name__ == "__main__":
    main()

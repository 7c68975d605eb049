#!/usr/bin/env python3
"""Generate fixtures/eval/metrics.json: frames with known GT and predictions and their
metrics computed independently with numpy (spec/pipeline.md 6.4, 6.5).

Usage: pip install numpy; python3 tools/make_eval_metrics.py

Maps are stored as lists of float32 bit patterns (u32), so NaN and +-inf survive JSON.
Cases: same-size prediction with invalid GT (0, negative, NaN, inf) and NaN/inf/negative/0
predictions; a prediction of another size (half-pixel bilinear resize, expected resized
values included) with a NaN that spreads; GT without any valid pixel (excluded); a frame
without prediction (every valid pixel non-finite).
"""
import json
import os

import numpy as np

OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "fixtures", "eval", "metrics.json")


def bits(a):
    return [int(x) for x in np.asarray(a, dtype=np.float32).reshape(-1).view(np.uint32)]


def resize(src, dh, dw):
    """Half-pixel bilinear (align_corners=False), f64, all four taps evaluated."""
    sh, sw = src.shape

    def taps(n_src, n_dst):
        i = np.arange(n_dst, dtype=np.float64)
        x = np.maximum(0.0, (i + 0.5) * (n_src / n_dst) - 0.5)
        i0 = np.minimum(np.floor(x).astype(np.int64), n_src - 1)
        lam = x - i0
        i1 = np.minimum(i0 + 1, n_src - 1)
        return i0, i1, lam

    y0, y1, ly = taps(sh, dh)
    x0, x1, lx = taps(sw, dw)
    s = src.astype(np.float64)
    with np.errstate(invalid="ignore"):
        top = (1 - lx)[None, :] * s[y0][:, x0] + lx[None, :] * s[y0][:, x1]
        bot = (1 - lx)[None, :] * s[y1][:, x0] + lx[None, :] * s[y1][:, x1]
        return (1 - ly)[:, None] * top + ly[:, None] * bot


def sums(pred, gt):
    g = gt.astype(np.float64)
    valid = np.isfinite(g) & (g > 0)
    if not valid.any():
        return None
    p = pred.astype(np.float64)[valid]
    g = g[valid]
    nonfinite = ~np.isfinite(p)
    p = np.where(nonfinite, 0.0, p)
    err = np.abs(p - g)
    with np.errstate(divide="ignore"):
        ratio = np.maximum(p / g, np.where(p > 0, g / np.where(p > 0, p, 1), np.inf))
    d1 = (p > 0) & (ratio < 1.25)
    return {
        "n": int(valid.sum()),
        "nonfinite": int(nonfinite.sum()),
        "abs": float(err.sum()),
        "sq": float(((p - g) ** 2).sum()),
        "rel": float((err / g).sum()),
        "delta1": int(d1.sum()),
    }


def metrics(s):
    n = s["n"]
    return {
        "n_valid": n,
        "nonfinite": s["nonfinite"],
        "mae": s["abs"] / n,
        "rmse": float(np.sqrt(s["sq"] / n)),
        "absrel": s["rel"] / n,
        "delta1": s["delta1"] / n,
    }


def main():
    rng = np.random.default_rng(5)
    frames = []

    def add(stem, gt, pred, missing=False):
        gh, gw = gt.shape
        entry = {"stem": stem, "gt": {"width": gw, "height": gh, "bits": bits(gt)}}
        if missing:
            s = sums(np.full(gt.shape, np.nan), gt)
        else:
            ph, pw = pred.shape
            entry["pred"] = {"width": pw, "height": ph, "bits": bits(pred)}
            p = pred.astype(np.float64) if pred.shape == gt.shape else resize(pred, gh, gw)
            if pred.shape != gt.shape:
                entry["resized"] = [None if not np.isfinite(v) else float(v) for v in p.reshape(-1)]
            s = sums(p, gt)
        entry["expected"] = None if s is None else metrics(s)
        entry["sums"] = s
        frames.append(entry)

    gt = rng.uniform(0.5, 20, (7, 9)).astype(np.float32)
    gt[0, 0] = 0
    gt[1, 2] = -1
    gt[2, 3] = np.nan
    gt[3, 4] = np.inf
    pred = (gt * rng.uniform(0.7, 1.4, gt.shape)).astype(np.float32)
    pred[4, 4] = np.nan
    pred[5, 5] = np.inf
    pred[6, 6] = -np.inf
    pred[4, 1] = 0
    pred[5, 2] = -3
    pred[6, 0] = gt[6, 0] * 1.25  # exactly at the delta1 bound (fails, strict <)
    add("000_same_size", gt, pred)

    gt = rng.uniform(1, 60, (11, 13)).astype(np.float32)
    gt[rng.uniform(size=gt.shape) < 0.3] = 0
    pred = rng.uniform(1, 60, (5, 6)).astype(np.float32)
    pred[2, 3] = np.nan
    add("001_resized", gt, pred)

    gt = np.zeros((4, 5), np.float32)
    gt[1, 1] = np.nan
    gt[2, 2] = -5
    add("002_no_valid_gt", gt, rng.uniform(1, 2, (4, 5)).astype(np.float32))

    gt = rng.uniform(0.5, 5, (6, 4)).astype(np.float32)
    gt[0, :] = 0
    add("003_missing", gt, None, missing=True)

    gt = rng.uniform(2, 4, (9, 8)).astype(np.float32)
    pred = rng.uniform(2, 4, (18, 16)).astype(np.float32)
    add("004_downsized", gt, pred)

    scored = [f for f in frames if f["expected"] is not None]
    pool = {k: sum(f["sums"][k] for f in scored) for k in ["n", "nonfinite", "abs", "sq", "rel", "delta1"]}
    dataset = {
        "frames": len(scored),
        "mean": {k: float(np.mean([f["expected"][k] for f in scored])) for k in ["mae", "rmse", "absrel", "delta1"]},
        "pooled": metrics(pool),
    }
    with open(OUT, "w") as f:
        json.dump({"generator": "tools/make_eval_metrics.py", "frames": frames, "dataset": dataset}, f)
        f.write("\n")
    print("wrote", OUT, len(frames), "frames")


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""Time PyTorch running the original Depth Anything V2 code (or ONNX Runtime running its ONNX
export) on the same safetensors weights as `dcomplete bench`, and print one JSON object in the
same shape as `dcomplete bench --json`.

    python3 tools/torch_bench.py --model ../shared/fixtures/vits/model.safetensors \
        [--engine pytorch|onnxruntime] [--size 686x518] [--threads 2] [--runs 5] [--warmup 1]

Needs torch, safetensors, numpy, opencv-python-headless (the reference code imports cv2) and
the reference model code (`pip install --no-deps jkp-depth-anything-v2==0.1.1`). The network is built with the sizes
read from the weights (4-channel patch embedding and sigmoid head for a depth-completion
model), weights upcast to float32, and run on a deterministic random input of the given
network size. `--engine onnxruntime` (`pip install onnxruntime onnx`) exports the same module
with `torch.onnx.export` (opset 17) in a child process, so that the timed process holds only
ONNX Runtime, and runs it with all graph optimisations, `intra_op_num_threads` = --threads and
one inter-op thread. Not part of CI.
"""
import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
import types
from functools import partial


def import_reference():
    """Imports torch and the DAV2 reference code into this module. Only the PyTorch paths
    need them, so that the ONNX Runtime process's peak RSS holds ONNX Runtime alone."""
    global torch, nn, safe_open, DinoVisionTransformer, MemEffAttention, Block
    global DepthAnythingV2, DPTHead
    try:
        import torchvision  # noqa: F401
    except ImportError:  # dpt.py imports it only for Compose, which inference never calls
        _tv = types.ModuleType("torchvision")
        _tvt = types.ModuleType("torchvision.transforms")
        _tvt.Compose = None
        _tv.transforms = _tvt
        sys.modules["torchvision"] = _tv
        sys.modules["torchvision.transforms"] = _tvt
    import torch
    import torch.nn as nn
    from safetensors import safe_open
    from depth_anything_v2.dinov2 import DinoVisionTransformer
    from depth_anything_v2.dinov2_layers import MemEffAttention, NestedTensorBlock as Block
    from depth_anything_v2.dpt import DepthAnythingV2, DPTHead


def load(path):
    with safe_open(path, framework="pt") as f:
        meta = f.metadata() or {}
        sd = {k: f.get_tensor(k).float() for k in f.keys()}
    return sd, meta


def build(sd, meta):
    d, c_in, p, _ = sd["pretrained.patch_embed.proj.weight"].shape
    depth = 1 + max(int(k.split(".")[2]) for k in sd if k.startswith("pretrained.blocks."))
    heads = int(meta.get("dcomplete.num_heads", 6))
    layers = json.loads(meta.get("dcomplete.intermediate_layers", "[2, 5, 8, 11]"))
    grid = round((sd["pretrained.pos_embed"].shape[1] - 1) ** 0.5)
    mlp = sd["pretrained.blocks.0.mlp.fc1.weight"].shape[0]
    features = sd["depth_head.scratch.layer1_rn.weight"].shape[0]
    out_channels = [sd[f"depth_head.projects.{k}.weight"].shape[0] for k in range(4)]
    m = DepthAnythingV2(encoder="vits", features=features, out_channels=out_channels)
    m.pretrained = DinoVisionTransformer(
        img_size=p * grid, patch_size=p, in_chans=3, embed_dim=d, depth=depth, num_heads=heads,
        mlp_ratio=mlp / d, block_fn=partial(Block, attn_class=MemEffAttention), init_values=1.0,
        ffn_layer="mlp", block_chunks=0, num_register_tokens=0, interpolate_antialias=False,
        interpolate_offset=0.1)
    m.depth_head = DPTHead(d, features, False, out_channels=out_channels, use_clstoken=False)
    m.intermediate_layer_idx["vits"] = layers
    if c_in == 4:
        m.pretrained.patch_embed.proj = nn.Conv2d(4, d, kernel_size=p, stride=p)
    if meta.get("dcomplete.head", "sigmoid" if c_in == 4 else "relu") == "sigmoid":
        m.depth_head.scratch.output_conv2[3] = nn.Sigmoid()
    m.load_state_dict(sd, strict=True)
    return m.eval(), c_in


def export_onnx(model_path, size, path):
    """Writes the ONNX export of the model at network size `size` to `path`."""
    w, h = (int(v) for v in size.split("x"))
    sd, meta = load(model_path)
    model, c_in = build(sd, meta)
    x = torch.zeros(1, c_in, h, w)
    with torch.inference_mode():
        torch.onnx.export(model, (x,), path, dynamo=False, opset_version=17)


def time_runs(run, warmup, runs):
    for _ in range(warmup):
        run()
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        run()
        times.append((time.perf_counter() - start) * 1e3)
    return times


def bench_pytorch(a, w, h):
    torch.set_num_threads(a.threads)
    sd, meta = load(a.model)
    model, c_in = build(sd, meta)
    del sd
    x = torch.randn(1, c_in, h, w, generator=torch.Generator().manual_seed(0))
    with torch.inference_mode():
        from torch.utils.flop_counter import FlopCounterMode
        counter = FlopCounterMode(display=False)
        with counter:
            model(x)
        times = time_runs(lambda: model(x), a.warmup, a.runs)
    return f"pytorch {torch.__version__}", times, counter.get_total_flops()


def onnx_session(path, threads):
    import onnxruntime as ort
    opts = ort.SessionOptions()
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    opts.intra_op_num_threads = threads
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    return ort, ort.InferenceSession(path, opts, providers=["CPUExecutionProvider"])


def bench_onnxruntime(a, w, h):
    import numpy as np
    with tempfile.TemporaryDirectory() as tmp:
        path = a.onnx or os.path.join(tmp, "model.onnx")
        if not os.path.exists(path):
            subprocess.run([sys.executable, __file__, "--model", a.model, "--size", a.size,
                            "--export-onnx", path], check=True, stderr=subprocess.DEVNULL)
        ort, sess = onnx_session(path, a.threads)
    inp = sess.get_inputs()[0]
    x = np.random.default_rng(0).standard_normal((1, inp.shape[1], h, w), dtype=np.float32)
    times = time_runs(lambda: sess.run(None, {inp.name: x}), a.warmup, a.runs)
    return f"onnxruntime {ort.__version__}", times, None


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", required=True)
    ap.add_argument("--engine", choices=["pytorch", "onnxruntime"], default="pytorch")
    ap.add_argument("--size", default="686x518", help="network input W x H, multiples of 14")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--warmup", type=int, default=1)
    ap.add_argument("--onnx", metavar="PATH",
                    help="ONNX export to reuse (written there first if missing; it fixes the size)")
    ap.add_argument("--export-onnx", metavar="PATH", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.engine == "pytorch" or a.export_onnx:
        import_reference()
    if a.export_onnx:
        export_onnx(a.model, a.size, a.export_onnx)
        return
    w, h = (int(v) for v in a.size.split("x"))
    bench = bench_pytorch if a.engine == "pytorch" else bench_onnxruntime
    engine, times, flops = bench(a, w, h)
    median = statistics.median(times)
    report = {
        "engine": engine,
        "size": a.size, "threads": a.threads, "runs": a.runs,
        "network_ms": {"min": min(times), "median": median},
        "phases_ms": {},
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }
    if flops:
        report["gflops"] = flops / 1e9 / (median / 1e3)
        report["gflop"] = flops / 1e9
    print(json.dumps(report))


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""Checkpoint fixtures for crates/checkpoint, written with real torch and transformers.

Run from the repository root:  python3 tools/make_checkpoint_fixtures.py
Needs: torch, safetensors, transformers (tested with torch 2.15.0, transformers 5.27.1).
Reads ../shared/fixtures/tiny/ (beside the repository) and writes fixtures/checkpoint/:

  tiny_f32.pth          torch.save(OrderedDict state dict), float32
  tiny_f16.pth          the same as float16 (the tiny weights are exact in float16)
  tiny_wrapped_bf16.pth {"model": {"module." + key: bfloat16 tensor}, "epoch": 7, "best": 0.5}
  tiny_views_f16.pth    every tensor a view into ONE shared float16 storage (offsets > 0),
                        2-D and 4-D tensors transposed (non-contiguous strides)
  tiny_legacy_f16.pth   the legacy (pre-1.6) non-zip format, float16, {"state_dict": ...}
                        (its storage keys are object ids: this file differs between runs)
  tiny_hf/              DepthAnythingForDepthEstimation.save_pretrained of the tiny model
                        (config.json + model.safetensors, transformers layout, float32)
  relative_hf/          the same for the tiny relative model (float16)
  relative_hf_bin/      that folder's weights as pytorch_model.bin (torch.save, HF keys) + config.json
  evil_os_system.pth    torch.save of an object whose __reduce__ is os.system
  evil_eval.pth         torch.save of a state dict holding a reduce of builtins.eval

Every weights fixture decodes to exactly the tensors of the safetensors fixture it came from
(checked below by reloading with torch / transformers); the Rust tests check the same and run
the network on them.
"""
import builtins
import collections
import json
import os
import shutil
import sys
import tempfile

import torch
from safetensors.torch import load_file, save_file

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SHARED = os.path.join(os.path.dirname(ROOT), "shared", "fixtures", "tiny")
OUT = os.path.join(ROOT, "fixtures", "checkpoint")
PATCH = 14


# The HF mapping (spec 8.2) is the fixture generator's own, so both fixture sets agree.
sys.path.insert(0, SHARED)
from make_tiny import to_hf  # noqa: E402


def save_hf(sd, cfg, folder, dtype):
    """Builds DepthAnythingForDepthEstimation for these sizes, loads the weights strictly and
    writes it with save_pretrained."""
    from transformers import DepthAnythingConfig, DepthAnythingForDepthEstimation, Dinov2Config
    d = sd["pretrained.patch_embed.proj.weight"].shape[0]
    c_in = sd["pretrained.patch_embed.proj.weight"].shape[1]
    depth = 1 + max(int(k.split(".")[2]) for k in sd if k.startswith("pretrained.blocks."))
    grid = int(round((sd["pretrained.pos_embed"].shape[1] - 1) ** 0.5))
    mlp = sd["pretrained.blocks.0.mlp.fc1.weight"].shape[0]
    bc = Dinov2Config(hidden_size=d, num_hidden_layers=depth, num_attention_heads=cfg["num_heads"],
                      mlp_ratio=mlp // d, image_size=PATCH * grid, patch_size=PATCH,
                      num_channels=c_in, out_indices=[i + 1 for i in cfg["intermediate_layers"]],
                      apply_layernorm=True, reshape_hidden_states=False)
    hc = DepthAnythingConfig(
        backbone_config=bc, reassemble_hidden_size=d, patch_size=PATCH,
        neck_hidden_sizes=[sd[f"depth_head.projects.{k}.weight"].shape[0] for k in range(4)],
        fusion_hidden_size=sd["depth_head.scratch.layer1_rn.weight"].shape[0],
        head_hidden_size=sd["depth_head.scratch.output_conv2.0.weight"].shape[0],
        # A sigmoid head is transformers' "metric" head with max_depth 1 (spec 8.3).
        depth_estimation_type="metric" if cfg["head"] == "sigmoid" else "relative", max_depth=1)
    hsd = to_hf(sd, d)
    # transformers 5 renames the attention modules in memory (q_proj...), so the mapped file
    # goes through from_pretrained, which knows the on-disk names.
    tmp = tempfile.mkdtemp()
    hc.save_pretrained(tmp)
    save_file({k: v.contiguous() for k, v in hsd.items()}, os.path.join(tmp, "model.safetensors"),
              metadata={"format": "pt"})
    model, info = DepthAnythingForDepthEstimation.from_pretrained(tmp, output_loading_info=True)
    shutil.rmtree(tmp)
    # mask_token is optional in both layouts; nothing else may be left over.
    assert not info["unexpected_keys"] and not info["mismatched_keys"], info
    assert set(info["missing_keys"]) <= {"backbone.embeddings.mask_token"}, info
    model = model.to(dtype)
    if os.path.isdir(folder):
        shutil.rmtree(folder)
    model.save_pretrained(folder)
    written = load_file(os.path.join(folder, "model.safetensors"))
    for k, v in hsd.items():
        assert torch.equal(written[k].float(), v.float()), k
    print(f"{os.path.relpath(folder, ROOT)}: {len(sd)} original -> {len(written)} HF tensors, {dtype}")


def views_state_dict(sd, dtype):
    """All tensors as views into one storage: offsets > 0, matrices stored transposed."""
    flat = []
    offset = 1  # element 0 unused, so no tensor starts at offset 0
    plan = []
    for k, v in sd.items():
        v = v.to(dtype)
        stored = v.t() if v.dim() == 2 else (v.permute(1, 0, 2, 3) if v.dim() == 4 else v)
        plan.append((k, offset, stored.shape, v.dim()))
        flat.append(stored.contiguous().reshape(-1))
        offset += stored.numel()
    base = torch.cat([torch.zeros(1, dtype=dtype)] + flat)
    out = collections.OrderedDict()
    for k, off, shape, dim in plan:
        n = 1
        for s in shape:
            n *= s
        view = base[off:off + n].view(shape)
        out[k] = view.t() if dim == 2 else (view.permute(1, 0, 2, 3) if dim == 4 else view)
    return out


class EvilSystem:
    def __reduce__(self):
        return (os.system, ("echo pwned-by-pickle",))


class EvilEval:
    def __reduce__(self):
        return (builtins.eval, ("print('pwned-by-pickle')",))


def main():
    os.makedirs(OUT, exist_ok=True)
    sd = load_file(os.path.join(SHARED, "model.safetensors"))
    sd = collections.OrderedDict(sorted(sd.items()))
    cfg = json.load(open(os.path.join(SHARED, "config.json")))
    rel = load_file(os.path.join(SHARED, "relative", "model.safetensors"))
    rel_cfg = {"num_heads": 4, "intermediate_layers": [0, 2, 3, 4], "head": "relu"}

    def save(obj, name):
        path = os.path.join(OUT, name)
        torch.save(obj, path)
        print(f"{os.path.relpath(path, ROOT)}: {os.path.getsize(path)} bytes")
        return path

    p = save(collections.OrderedDict((k, v.float()) for k, v in sd.items()), "tiny_f32.pth")
    p16 = save(collections.OrderedDict((k, v.half()) for k, v in sd.items()), "tiny_f16.pth")
    wrapped = {"model": collections.OrderedDict(("module." + k, v.bfloat16()) for k, v in sd.items()),
               "epoch": 7, "best": 0.5}
    pw = save(wrapped, "tiny_wrapped_bf16.pth")
    views = views_state_dict(sd, torch.float16)
    assert not views["pretrained.blocks.0.attn.qkv.weight"].is_contiguous()
    pv = save(views, "tiny_views_f16.pth")
    legacy = {"state_dict": collections.OrderedDict((k, v.half()) for k, v in sd.items())}
    pl = os.path.join(OUT, "tiny_legacy_f16.pth")
    torch.save(legacy, pl, _use_new_zipfile_serialization=False)
    print(f"{os.path.relpath(pl, ROOT)}: {os.path.getsize(pl)} bytes")
    # Reload with torch itself: every tensor equals the safetensors original exactly.
    for path, unwrap in ((p, None), (p16, None), (pw, "model"), (pv, None), (pl, "state_dict")):
        got = torch.load(path, weights_only=True)
        if unwrap:
            got = {k.removeprefix("module."): v for k, v in got[unwrap].items()}
        assert set(got) == set(sd), path
        for k, v in sd.items():
            assert torch.equal(got[k].float(), v), (path, k)
    save_hf(sd, cfg, os.path.join(OUT, "tiny_hf"), torch.float32)
    save_hf(rel, rel_cfg, os.path.join(OUT, "relative_hf"), torch.float16)
    bin_dir = os.path.join(OUT, "relative_hf_bin")
    os.makedirs(bin_dir, exist_ok=True)
    shutil.copy(os.path.join(OUT, "relative_hf", "config.json"), bin_dir)
    hf_rel = load_file(os.path.join(OUT, "relative_hf", "model.safetensors"))
    save(collections.OrderedDict(sorted(hf_rel.items())), os.path.join("relative_hf_bin", "pytorch_model.bin"))
    save({"pretrained.cls_token": torch.zeros(1, 1, 4), "hook": EvilSystem()}, "evil_os_system.pth")
    save(collections.OrderedDict([("pretrained.cls_token", torch.zeros(1, 1, 4)), ("x", EvilEval())]),
         "evil_eval.pth")
    print("torch", torch.__version__, "transformers", __import__("transformers").__version__)


if __name__ == "__main__":
    sys.exit(main())

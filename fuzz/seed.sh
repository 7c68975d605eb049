#!/usr/bin/env bash
# Seeds corpus/<target>/ from the repository's and the shared fixtures. Run from anywhere;
# corpus/ is gitignored. The ROS message seeds are cut out of the MCAP fixtures with the
# Python `mcap` package when it is installed (otherwise those corpora start from the
# decoders' own inputs only).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
repo="$here/.."
shared="$repo/../shared/fixtures"
corpus="$here/corpus"

seed() { # seed <target> <file>...
    local target="$1"
    shift
    mkdir -p "$corpus/$target"
    for f in "$@"; do
        [ -f "$f" ] && cp "$f" "$corpus/$target/$(basename "$(dirname "$f")")_$(basename "$f")"
    done
    return 0
}

# A one-byte selector in front of the file (targets depth_read, mcap_replay, ros_message).
seed_with() { # seed_with <target> <selector byte, decimal> <file>...
    local target="$1" pick="$2"
    shift 2
    mkdir -p "$corpus/$target"
    for f in "$@"; do
        [ -f "$f" ] || continue
        { printf "\\$(printf '%03o' "$pick")"; cat "$f"; } \
            >"$corpus/$target/${pick}_$(basename "$(dirname "$f")")_$(basename "$f")"
    done
}

seed points_csv "$repo"/fixtures/demo/sparse/*.csv
seed intrinsics_json "$repo"/fixtures/demo/intrinsics.json
seed safetensors "$repo"/fixtures/tiny/relative/input.safetensors "$repo"/fixtures/tiny/input.safetensors
seed checkpoint_pth "$repo"/fixtures/checkpoint/evil_*.pth "$repo"/fixtures/checkpoint/relative_hf_bin/pytorch_model.bin \
    "$repo"/fixtures/checkpoint/tiny_legacy_f16.pth "$repo"/fixtures/checkpoint/tiny_views_f16.pth
seed hf_config "$repo"/fixtures/checkpoint/*/config.json "$repo"/fixtures/tiny/config.json
seed image_decode "$repo"/fixtures/io/ref_7x5_rgb.png "$repo"/fixtures/eval/images/*.png \
    "$shared"/io/ref_7x5_preview.png
seed_with depth_read 0 "$shared"/io/*.exr
seed_with depth_read 1 "$shared"/io/ref_7x5_mm.png "$repo"/fixtures/demo/gt/000000.png
seed_with depth_read 2 "$shared"/io/*.npy "$repo"/fixtures/infer_expected/000000.npy
for pick in 0 1; do
    seed_with mcap_replay "$pick" "$repo"/fixtures/mcap/cases/*.mcap "$shared"/mcap/*.mcap
done
seed pointcloud2_layout /dev/null
printf '\x00\x04\x04\x03\x00\x00\x00\x01\x04\x07\x01\x02\x08\x07\x01\x0c\x30' \
    >"$corpus/pointcloud2_layout/xyz_f32_4x4"

if python3 -c 'import mcap' 2>/dev/null; then
    python3 - "$corpus/ros_message" "$repo"/fixtures/mcap/cases/*.mcap "$shared"/mcap/*.mcap <<'PY'
import os, sys
from mcap.reader import make_reader
kinds = {"Image": 0, "CompressedImage": 1, "CameraInfo": 2, "PointCloud2": 3,
         "PointCloud": 4, "TFMessage": 5, "tfMessage": 5}
out = sys.argv[1]
os.makedirs(out, exist_ok=True)
seen = {}
for path in sys.argv[2:]:
    try:
        with open(path, "rb") as f:
            for schema, channel, message in make_reader(f).iter_messages():
                kind = kinds.get(schema.name.rsplit("/", 1)[-1]) if schema else None
                wire = {"cdr": 0, "ros1": 1}.get(channel.message_encoding)
                if kind is None or wire is None:
                    continue
                key = (kind, wire)
                if seen.get(key, 0) >= 4 or len(message.data) > 200_000:
                    continue
                seen[key] = seen.get(key, 0) + 1
                pick = kind << 1 | wire
                name = f"{pick}_{os.path.basename(path)}_{seen[key]}"
                with open(os.path.join(out, name), "wb") as g:
                    g.write(bytes([pick]) + message.data)
    except Exception as e:  # a deliberately damaged fixture: take what was read
        print(f"{path}: {e}", file=sys.stderr)
PY
fi
for d in "$corpus"/*/; do
    echo "$(basename "$d"): $(find "$d" -type f | wc -l) seeds"
done

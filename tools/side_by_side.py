#!/usr/bin/env python3
"""Issue 8's comparison: dcomplete, PyTorch and ONNX Runtime on the same weights, input size
and thread count, in one run with the engines interleaved, and the FMA peak measured beside.

    python3 tools/side_by_side.py --model ../shared/fixtures/vits/model.safetensors \\
        [--dcomplete target/release/dcomplete] [--sizes 686x518,490x364,350x266] \\
        [--threads 1,2] [--rounds 2] [--runs 5]

Each engine process loads once, warms up once and times --runs forward passes; the engines
take turns (dcomplete, PyTorch, ONNX Runtime) for --rounds rounds per configuration, and the
table gives the median over all timed runs of an engine. ONNX exports are cached per size in
a temporary folder. Prints a Markdown table and, last, one JSON line. Not part of CI.
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))


def run_json(cmd):
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def fma_peak(threads):
    exe = os.path.join(tempfile.gettempdir(), "dcomplete_fma_peak")
    subprocess.run(["gcc", "-O3", "-march=native", "-pthread", os.path.join(HERE, "fma_peak.c"),
                    "-o", exe], check=True)
    lines = subprocess.run([exe], check=True, capture_output=True, text=True).stdout.splitlines()
    peaks = {json.loads(l)["threads"]: json.loads(l)["gflops"] for l in lines}
    return {t: peaks[t] for t in threads}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", required=True)
    ap.add_argument("--dcomplete", default=os.path.join(HERE, "..", "target", "release", "dcomplete"))
    ap.add_argument("--sizes", default="686x518,490x364,350x266")
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--runs", type=int, default=5)
    a = ap.parse_args()
    threads = [int(t) for t in a.threads.split(",")]
    peak = fma_peak(threads)
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for size in a.sizes.split(","):
            onnx = os.path.join(tmp, f"{size}.onnx")
            for t in threads:
                common = ["--model", a.model, "--size", size, "--threads", str(t),
                          "--runs", str(a.runs), "--warmup", "1"]
                engines = {
                    "dcomplete": [a.dcomplete, "bench", *common, "--json"],
                    "pytorch": [sys.executable, os.path.join(HERE, "torch_bench.py"), *common],
                    "onnxruntime": [sys.executable, os.path.join(HERE, "torch_bench.py"), *common,
                                    "--engine", "onnxruntime", "--onnx", onnx],
                }
                times = {e: [] for e in engines}
                rss = {}
                gflop = None
                for _ in range(a.rounds):
                    for e, cmd in engines.items():
                        r = run_json(cmd)
                        # Each process reports min and median of its runs; the medians of
                        # the rounds are pooled.
                        times[e].append(r["network_ms"]["median"])
                        rss[e] = max(rss.get(e, 0), r.get("peak_rss_mb", 0))
                        if e == "dcomplete":
                            gflop = r["gflops"] * r["network_ms"]["median"] / 1e3
                row = {"size": size, "threads": t, "fma_peak_gflops": peak[t], "gflop": gflop}
                for e in engines:
                    row[e] = {"median_ms": statistics.median(times[e]), "rounds_ms": times[e],
                              "peak_rss_mb": rss[e]}
                best_other = min(row["pytorch"]["median_ms"], row["onnxruntime"]["median_ms"])
                row["ratio"] = row["dcomplete"]["median_ms"] / best_other
                row["share_of_peak"] = gflop / (row["dcomplete"]["median_ms"] / 1e3) / peak[t]
                results.append(row)
                print(f"done {size} x{t}", file=sys.stderr)
    print("| size | threads | dcomplete ms | PyTorch ms | ONNX Runtime ms | ratio | % of FMA peak |")
    print("|---|---|---|---|---|---|---|")
    for r in results:
        print(f"| {r['size']} | {r['threads']} | {r['dcomplete']['median_ms']:.0f} | "
              f"{r['pytorch']['median_ms']:.0f} | {r['onnxruntime']['median_ms']:.0f} | "
              f"{r['ratio']:.2f} | {100 * r['share_of_peak']:.0f} % |")
    print(json.dumps({"fma_peak_gflops": peak, "results": results}))


if __name__ == "__main__":
    main()

"""Interleaved A/B timing of dcomplete builds (or settings) on this machine.

Runs `dcomplete bench --json` for each configuration in turn, round after round, so that a
host whose speed drifts slows every configuration alike, and prints per configuration the
minimum and median network time and the minimum of each phase. Not part of CI.

    python3 tools/ab_bench.py --model M --threads 2 --rounds 4 \
        "BIN=/tmp/dcomplete-before" "BIN=/tmp/dcomplete-after"

A configuration is a space-separated list of KEY=VALUE: BIN=path selects the binary, any other
key is set in the environment of that run.
"""
import argparse
import json
import os
import statistics
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", required=True)
    ap.add_argument("--dcomplete", default=os.path.join(HERE, "..", "target", "release", "dcomplete"))
    ap.add_argument("--threads", default="1")
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--size", default="686x518")
    ap.add_argument("configs", nargs="+")
    a = ap.parse_args()
    results = {c: [] for c in a.configs}
    for _ in range(a.rounds):
        for c in a.configs:
            env, binary = dict(os.environ), a.dcomplete
            for kv in c.split():
                key, value = kv.split("=", 1)
                if key == "BIN":
                    binary = value
                else:
                    env[key] = value
            cmd = [binary, "bench", "--model", a.model, "--size", a.size, "--threads", a.threads,
                   "--runs", str(a.runs), "--warmup", "1", "--json"]
            out = subprocess.run(cmd, env=env, capture_output=True, text=True)
            if out.returncode:
                sys.exit(f"{c}: {out.stderr.strip()}")
            results[c].append(json.loads(out.stdout.strip().splitlines()[-1]))
    for c, runs in results.items():
        net_min = min(r["network_ms"]["min"] for r in runs)
        net_med = statistics.median(r["network_ms"]["median"] for r in runs)
        phases = {k: min(r["phases_ms"][k]["min"] for r in runs) for k in runs[0]["phases_ms"]}
        detail = " ".join(f"{k} {v:.1f}" for k, v in sorted(phases.items()))
        print(f"{c}: network min {net_min:.1f} ms, median {net_med:.1f} ms | {detail}")


if __name__ == "__main__":
    main()

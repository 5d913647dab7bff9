#!/usr/bin/env python3
"""Retargeted joint jerk of generated reactions against the ground truth's (issue 18's goal).

For every test clip of a dataset whose first caption asks for touch (the words of
`symoflow_model::eval::motion::contact_kind`), the ground-truth person 2 and each model's
reaction to person 1 (`symoflow generate --text CAPTION --partner person1.npy`) are retargeted
onto a robot (`symoflow retarget --mode upper_body`, output filter on) and the report's
`joint_jitter_rad_s3` (mean joint jerk, rad/s^3) collected. Prints one JSON object: per model
the median over clips and its ratio to the ground truth's median.

Usage: scripts/retarget_jerk.py --symoflow BIN --data DIR --model NAME=DIR [--model ...]
       [--robot op3] [--clips N] [--contact-candidates K] [--out FILE.json]
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile


def asks_for_touch(caption: str) -> bool:
    c = caption.lower()
    return any(w in c for w in ("hug", "embrace", "handshake", "high five", "high-five", "clap",
                                "palms together")) or ("shake" in c and "hand" in c)


def run(cmd):
    out = subprocess.run(cmd, capture_output=True, text=True)
    if out.returncode != 0:
        sys.exit(f"{' '.join(cmd)} failed ({out.returncode}):\n{out.stderr}")
    return out.stdout


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--symoflow", required=True)
    ap.add_argument("--data", required=True)
    ap.add_argument("--model", action="append", required=True, help="NAME=DIR")
    ap.add_argument("--robot", default="op3")
    ap.add_argument("--clips", type=int, default=0, help="at most this many clips (0: all)")
    ap.add_argument("--contact-candidates", type=int, default=1)
    ap.add_argument("--out")
    a = ap.parse_args()
    models = []
    for m in a.model:
        name, _, path = m.partition("=")
        if not path:
            sys.exit(f"--model {m}: expected NAME=DIR")
        models.append((name, path))
    with open(os.path.join(a.data, "test.txt")) as f:
        ids = [line.strip() for line in f if line.strip()]
    clips = []
    for i in ids:
        with open(os.path.join(a.data, "annots", f"{i}.txt")) as f:
            caption = f.readline().strip()
        if asks_for_touch(caption):
            clips.append((i, caption))
    if a.clips:
        clips = clips[: a.clips]
    if not clips:
        sys.exit(f"no test clip of {a.data} asks for touch")

    def jerk(npy, tmp):
        rep = json.loads(run([a.symoflow, "retarget", "--robot", a.robot, "--mode", "upper_body",
                              "--input", npy, "--out", os.path.join(tmp, "rt.csv"), "--json",
                              "--no-smoothing-report"]))
        return rep["joint_jitter_rad_s3"]

    per = {"ground_truth": []}
    per.update({name: [] for name, _ in models})
    with tempfile.TemporaryDirectory() as tmp:
        for i, caption in clips:
            p1 = os.path.join(a.data, "motions_processed", "person1", f"{i}.npy")
            p2 = os.path.join(a.data, "motions_processed", "person2", f"{i}.npy")
            per["ground_truth"].append(jerk(p2, tmp))
            for name, path in models:
                out = os.path.join(tmp, "gen.npy")
                guide = ["--contact-candidates", str(a.contact_candidates)]
                run([a.symoflow, "generate", "--model", path, "--text", caption, "--partner", p1,
                     "--out", out] + (guide if a.contact_candidates > 1 else []))
                per[name].append(jerk(os.path.join(tmp, "gen.p2.npy"), tmp))
    gt = statistics.median(per["ground_truth"])
    report = {
        "robot": a.robot,
        "clips": len(clips),
        "contact_candidates": a.contact_candidates,
        "median_joint_jerk_rad_s3": {k: statistics.median(v) for k, v in per.items()},
        "ratio_to_ground_truth": {k: statistics.median(v) / gt for k, v in per.items()},
        "per_clip": per,
    }
    text = json.dumps(report, indent=1)
    if a.out:
        with open(a.out, "w") as f:
            f.write(text)
    print(text)


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""Converts the authors' imitated-noise file into anf's feature histogram file.

The authors (bramgrooten/automatic-noise-filtering) ship
utils/noise_distributions/real_feats_distr_HalfCheetah.npy: np.save of a dict with
'probs' (one array of bin probabilities per original feature) and 'bin_edges' (one array
of edges per feature, one more than bins). Their sampler picks a bin by its probability,
then a value uniformly inside it, and noise feature i imitates original feature
i mod d_og: anf's imitated noise does the same with the file this writes, so

    python3 scripts/npy-to-histograms.py real_feats_distr_HalfCheetah.npy \
        --task HalfCheetah-v3 --out authors-halfcheetah.json
    anf train --task HalfCheetah-v3 --noise-fraction 0.9 --noise-histograms authors-halfcheetah.json

trains with exactly their noise. The .npy holds a pickle, which numpy can only read by
running it: convert files you trust. Needs numpy (Debian: apt-get install python3-numpy);
anf itself does not.
"""

import argparse
import json
import math
import sys

# Original features of each task (anf env info --task T prints them).
DIMS = {"HalfCheetah-v3": 17, "Hopper-v3": 11, "Walker2d-v3": 17, "Humanoid-v3": 376}
# What anf's loader accepts (noise/src/histogram.rs): masses summing to 1 within 1e-6,
# edges within +-1e9.
MASS_TOLERANCE = 1e-6
MAX_EDGE = 1e9


def fail(message):
    sys.exit(f"npy-to-histograms: {message}")


def load(path):
    try:
        import numpy as np
    except ImportError:
        fail("needs numpy (Debian: apt-get install python3-numpy; or pip install numpy)")
    try:
        # allow_pickle: the file is an object array holding a dict (see the docstring).
        stored = np.load(path, allow_pickle=True)
    except Exception as error:  # numpy raises OSError, ValueError or a pickle error
        fail(f"{path} is not a .npy file numpy can read: {type(error).__name__}: {error}")
    try:
        table = stored.item()
    except (ValueError, AttributeError):
        fail(f"{path} holds an array of shape {getattr(stored, 'shape', '?')}, not the authors' dict")
    if not isinstance(table, dict) or "probs" not in table or "bin_edges" not in table:
        keys = sorted(table) if isinstance(table, dict) else type(table).__name__
        fail(f"{path} holds {keys}, not a dict with 'probs' and 'bin_edges'")
    return [np.asarray(p, dtype=np.float64) for p in table["probs"]], [
        np.asarray(e, dtype=np.float64) for e in table["bin_edges"]
    ]


def features(probs, edges):
    if len(probs) != len(edges):
        fail(f"the file has {len(probs)} probability arrays but {len(edges)} edge arrays")
    out = []
    for i, (mass, edge) in enumerate(zip(probs, edges)):
        mass, edge = [float(m) for m in mass.ravel()], [float(e) for e in edge.ravel()]
        where = f"feature {i}"
        if len(edge) != len(mass) + 1 or len(mass) == 0:
            fail(f"{where} has {len(mass)} probabilities and {len(edge)} edges (need one edge more)")
        if not all(math.isfinite(e) and abs(e) <= MAX_EDGE for e in edge):
            fail(f"{where} has an edge that is not a finite number within +-{MAX_EDGE:g}")
        if any(b <= a for a, b in zip(edge, edge[1:])):
            fail(f"{where}: its edges do not increase strictly")
        if not all(math.isfinite(m) and m >= 0 for m in mass):
            fail(f"{where} has a negative or non-finite probability")
        total = math.fsum(mass)
        if abs(total - 1.0) > MASS_TOLERANCE:
            fail(f"{where}: its probabilities sum to {total!r}, not 1")
        out.append({"edges": edge, "mass": mass})
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("npy", help="the authors' file, e.g. real_feats_distr_HalfCheetah.npy")
    parser.add_argument("--task", required=True, choices=sorted(DIMS), help="the task its features come from")
    parser.add_argument("--out", required=True, help="anf's histogram file to write (JSON)")
    parser.add_argument(
        "--steps", type=int, default=10_000, help="env steps recorded (the paper's Appendix E: 10,000)"
    )
    args = parser.parse_args()
    if args.steps < 0:
        fail(f"--steps {args.steps}: give the number of env steps the recording took (0 or more)")
    probs, edges = load(args.npy)
    converted = features(probs, edges)
    if len(converted) != DIMS[args.task]:
        fail(f"the file has {len(converted)} features, {args.task} has {DIMS[args.task]}: give its task")
    document = {
        "format": "anf-feature-histograms",
        "version": 1,
        "task": args.task,
        "steps": args.steps,
        "policy": f"the authors' {args.npy.rsplit('/', 1)[-1]}",
        "features": converted,
    }
    with open(args.out, "w", encoding="utf-8") as out:
        # repr-exact floats: json writes the shortest text that reads back to the same double.
        json.dump(document, out, indent=1)
    print(f"wrote {len(converted)} feature histograms of {args.task} to {args.out}", file=sys.stderr)


if __name__ == "__main__":
    main()

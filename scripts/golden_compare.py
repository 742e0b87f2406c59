#!/usr/bin/env python3
"""Compare golden outputs (scripts/golden.sh): every JSON and CSV file of GOLDEN against NEW.

Numbers must agree to --rtol (0: bit for bit); keys that measure time or name the build are
skipped. Exit 0 when everything agrees, 1 with a line per difference otherwise.

    golden_compare.py GOLDEN NEW [--rtol 1e-12] [--loose PREFIX=RTOL ...] [--renamed OLD=NEW ...]

--loose gives the files whose names start with PREFIX their own tolerance: MUMPS's runs on
several ranks differ from run to run in the last digits (its reductions' order varies).
--renamed compares the golden files' JSON key OLD with NEW's key NEW: a key whose spelling
changed (center_outputs -> centre_outputs, 24 December 2026) must keep its value.
"""
import argparse
import json
import math
import os
import sys

# Keys whose values are the run's and not the model's.
SKIPPED = ("description", "seconds", "elapsed", "time", "version", "threads", "memory", "date", "path")


def skipped(key):
    return any(word in key.lower() for word in SKIPPED)


def close(a, b, rtol):
    if isinstance(a, float) and isinstance(b, float):
        if math.isnan(a) and math.isnan(b):
            return True
        return a == b or abs(a - b) <= rtol * max(abs(a), abs(b))
    return a == b


def compare(a, b, where, rtol, out):
    if isinstance(a, dict) and isinstance(b, dict):
        for key in sorted(set(a) | set(b)):
            if skipped(key):
                continue
            if key not in a or key not in b:
                out.append(f"{where}.{key}: only in {'new' if key in b else 'golden'}")
                continue
            compare(a[key], b[key], f"{where}.{key}", rtol, out)
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            out.append(f"{where}: {len(a)} items -> {len(b)}")
            return
        for i, (x, y) in enumerate(zip(a, b)):
            compare(x, y, f"{where}[{i}]", rtol, out)
    elif isinstance(a, (int, float)) and isinstance(b, (int, float)):
        if not close(float(a), float(b), rtol):
            out.append(f"{where}: {a!r} -> {b!r}")
    elif a != b:
        out.append(f"{where}: {a!r} -> {b!r}")


def renamed(value, renames):
    if isinstance(value, dict):
        return {renames.get(k, k): renamed(v, renames) for k, v in value.items()}
    if isinstance(value, list):
        return [renamed(v, renames) for v in value]
    return value


def csv_cells(path):
    with open(path) as f:
        rows = [line.rstrip("\n").split(",") for line in f]
    parsed = []
    for row in rows:
        cells = []
        for cell in row:
            try:
                cells.append(float(cell))
            except ValueError:
                cells.append(cell)
        parsed.append(cells)
    return parsed


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("golden")
    parser.add_argument("new")
    parser.add_argument("--rtol", type=float, default=0.0)
    parser.add_argument("--loose", action="append", default=[], metavar="PREFIX=RTOL")
    parser.add_argument("--renamed", action="append", default=[], metavar="OLD=NEW")
    args = parser.parse_args()
    renames = dict(x.split("=") for x in args.renamed)
    loose = [(prefix, float(rtol)) for prefix, rtol in (x.split("=") for x in args.loose)]
    differences = []
    names = sorted(n for n in os.listdir(args.golden) if n.endswith((".json", ".csv")))
    for name in names:
        old, new = os.path.join(args.golden, name), os.path.join(args.new, name)
        rtol = next((r for prefix, r in loose if name.startswith(prefix)), args.rtol)
        if not os.path.exists(new):
            differences.append(f"{name}: missing")
            continue
        if name.endswith(".json"):
            with open(old) as f, open(new) as g:
                compare(renamed(json.load(f), renames), json.load(g), name, rtol, differences)
        else:
            compare(csv_cells(old), csv_cells(new), name, rtol, differences)
    for line in differences[:200]:
        print(line)
    if differences:
        print(f"{len(differences)} differences in {len(names)} files", file=sys.stderr)
        return 1
    tolerances = f" to {args.rtol}" if args.rtol else " bit for bit"
    tolerances += "".join(f", {prefix}* to {r}" for prefix, r in loose)
    tolerances += "".join(f", {old} read as {new}" for old, new in renames.items())
    print(f"{len(names)} files agree{tolerances}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

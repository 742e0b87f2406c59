#!/usr/bin/env python3
"""Lists the C++ sources (.cc and .h) of src/, include/ and python/ longer than a limit, longest first.

A file that outgrows the limit holds more than one room (docs/architecture.md, "Where new things
go"): split it by purpose rather than raise the limit.

    file_lengths.py [--limit 900] [DIR ...]     exit 1 when one is longer
"""
import argparse
import sys

from function_lengths import source_files


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dirs", nargs="*", default=["src", "include", "python"])
    parser.add_argument("--limit", type=int, default=900)
    args = parser.parse_args()
    long = []
    for path in source_files(args.dirs, (".cc", ".h")):
        with open(path, encoding="utf-8") as f:
            lines = sum(1 for _ in f)
        if lines > args.limit:
            long.append((lines, path))
    for lines, path in sorted(long, reverse=True):
        print(f"{lines:5d}  {path}  (above {args.limit} lines)")
    return 1 if long else 0


if __name__ == "__main__":
    sys.exit(main())

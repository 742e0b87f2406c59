#!/usr/bin/env python3
"""Lists the functions of src/ (and python/) longer than a limit, longest first.

A function runs from a definition that opens at column 0 or inside a namespace (a line without
indentation ending in "{" after a parenthesis) to the closing brace at the same column, so its
lambdas count towards it. Google style (.clang-format) puts every top-level definition so.

    function_lengths.py [--limit 150] [DIR ...]     exit 1 when one is longer
"""
import argparse
import os
import re
import sys

START = re.compile(r"^[A-Za-z_].*\)\s*(const\s*)?(override\s*)?(noexcept\s*)?(->\s*[\w:<>]+\s*)?\{\s*$")


def functions(path):
    with open(path, encoding="utf-8") as f:
        lines = f.read().split("\n")
    i = 0
    while i < len(lines):
        line = lines[i]
        head = i
        # A signature may span lines: walk back to the line that starts it.
        if START.match(line) or (re.match(r"^\s+.*\)\s*(const\s*)?(override\s*)?\{\s*$", line)
                                 and i > 0 and re.match(r"^[A-Za-z_]", lines[i - 1])
                                 and "(" in lines[i - 1] and not lines[i - 1].rstrip().endswith(";")):
            if not START.match(line):
                head = i - 1
            name = re.sub(r"\(.*", "", lines[head]).split()[-1] if "(" in lines[head] else lines[head]
            if lines[head].startswith(("namespace", "struct", "class", "enum", "union", "extern", "#")):
                i += 1
                continue
            j = i + 1
            while j < len(lines) and not lines[j].startswith("}"):
                j += 1
            yield name, head + 1, j - head + 1
            i = j + 1
        else:
            i += 1


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dirs", nargs="*", default=["src"])
    parser.add_argument("--limit", type=int, default=150)
    args = parser.parse_args()
    long = []
    for top in args.dirs:
        for root, _, names in os.walk(top):
            for name in sorted(names):
                if name.endswith(".cc"):
                    path = os.path.join(root, name)
                    long += [(n, path, line, name_) for name_, line, n in functions(path)
                             if n > args.limit]
    for n, path, line, name in sorted(long, reverse=True):
        print(f"{n:5d}  {path}:{line}  {name}")
    return 1 if long else 0


if __name__ == "__main__":
    sys.exit(main())

#!/usr/bin/env python3
"""Lists the functions of src/ (and python/) longer than a limit, longest first.

A function runs from its signature at column 0 (over as many lines as it takes) to the closing
brace at column 0, so its lambdas count towards it; methods defined inside a class body are not
measured. Google style (.clang-format) puts every out-of-class definition so.

    function_lengths.py [--limit 150] [DIR ...]     exit 1 when one is longer
"""
import argparse
import os
import re
import sys

SKIP = ("namespace", "struct", "class", "enum", "union", "extern", "using", "typedef",
        "template", "#", "static_assert")


def functions(path):
    """(name, first line, length) of every top-level function definition of a .cc file."""
    with open(path, encoding="utf-8") as f:
        lines = f.read().split("\n")
    i = 0
    while i < len(lines):
        line = lines[i]
        if not re.match(r"^[A-Za-z_~]", line) or line.startswith(SKIP) or "(" not in line:
            i += 1
            continue
        # The signature runs on until a line ends in "{" (a definition) or ";" (a declaration).
        j = i
        while j < len(lines) and not lines[j].rstrip().endswith(("{", ";", "}")):
            j += 1
        # A declaration, a one-line definition ("{}" or "{ return x; }") or a variable.
        if j >= len(lines) or not lines[j].rstrip().endswith("{") or "=" in line.split("(")[0]:
            i = j + 1
            continue
        name = line.split("(")[0].split()[-1] if line.split("(")[0].split() else line
        k = j + 1
        while k < len(lines) and not lines[k].startswith("}"):
            k += 1
        yield name, i + 1, k - i + 1
        i = k + 1


def source_files(dirs, suffixes):
    """The files below dirs whose names end in one of suffixes, in walk order (sorted per folder)."""
    for top in dirs:
        for root, _, names in os.walk(top):
            for name in sorted(names):
                if name.endswith(suffixes):
                    yield os.path.join(root, name)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dirs", nargs="*", default=["src"])
    parser.add_argument("--limit", type=int, default=150)
    args = parser.parse_args()
    long = []
    for path in source_files(args.dirs, (".cc",)):
        long += [(n, path, line, name_) for name_, line, n in functions(path) if n > args.limit]
    for n, path, line, name in sorted(long, reverse=True):
        print(f"{n:5d}  {path}:{line}  {name}")
    return 1 if long else 0


if __name__ == "__main__":
    sys.exit(main())

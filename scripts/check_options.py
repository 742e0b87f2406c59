#!/usr/bin/env python3
"""The fit's settings, the CLI's flags and the Python properties, checked against docs/options.md.

    check_options.py ROOT LEVGP_BINARY PYTHONPATH

The settings are read from the headers: every member of FitOptions (model/fit_options.h) and,
recursively, of the options structs it nests, as a dotted path (search.penalty.lambda). The
table of docs/options.md names, for each setting, its `levgp fit` flag and its property of
levgp.Options (or "-": not exposed). The check fails, naming the entry, when a setting is missing
from the table or the table names one that does not exist, when a flag of the table is not in
`levgp fit --help` or a flag of --help is neither in the table nor among its listed non-setting
flags, and likewise for the Python properties. So none of the three can drift from the others.
"""
import os
import re
import subprocess
import sys

# The options structs and the headers that declare them.
STRUCTS = {
    "FitOptions": "include/levgp/model/fit_options.h",
    "ModelOptions": "include/levgp/model/fit_options.h",
    "SearchOptions": "include/levgp/optim/robust_fit.h",
    "HyperparameterOptions": "include/levgp/optim/robust_fit.h",
    "ResumeOptions": "include/levgp/optim/robust_fit.h",
    "Penalty": "include/levgp/optim/penalty.h",
    "RobustStart::Options": "include/levgp/optim/robust_start.h",
    "BinaryLeverageSearch::Options": "include/levgp/optim/binary_leverage_search.h",
    "LeverageOptimizer::Options": "include/levgp/optim/leverage_optimizer.h",
    "HyperparameterFit::Options": "include/levgp/optim/hyperparameter_fit.h",
    "LikelihoodOptions": "include/levgp/likelihood/likelihood_options.h",
    "FullScaleOptions": "include/levgp/kernels/kernel_matrix.h",
    "VecchiaOptions": "include/levgp/likelihood/vecchia_likelihood.h",
}
MEMBER = re.compile(r"^\s*([A-Za-z_][\w:<>,\s]*?(?:<[^;=]*>)?)\s+([a-z_][a-z0-9_]*)\s*(?:=[^;]*)?;")


def struct_body(text, name):
    """The text between the braces of `struct LEVGP_EXPORT <last part of name> {`."""
    short = name.split("::")[-1]
    match = re.search(r"struct LEVGP_EXPORT %s \{" % re.escape(short), text)
    if not match:
        sys.exit(f"check_options: struct {name} not found")
    depth, start = 1, match.end()
    for i in range(start, len(text)):
        depth += {"{": 1, "}": -1}.get(text[i], 0)
        if depth == 0:
            return text[start:i]
    sys.exit(f"check_options: struct {name} does not close")


def members(root, name):
    """(type, member) of the data members at the top level of the struct."""
    text = open(os.path.join(root, STRUCTS[name])).read()
    body = struct_body(text, name)
    out, depth, statement = [], 0, ""
    for line in body.splitlines():
        code = line.split("//")[0]
        if depth == 0 and code.strip():
            statement += " " + code.strip()
            if statement.rstrip().endswith(";"):
                match = MEMBER.match(statement.strip())
                if match and "(" not in match.group(1) and not statement.strip().startswith(
                        ("bool IsValid", "using", "static")):
                    out.append((" ".join(match.group(1).split()), match.group(2)))
                statement = ""
            elif statement.rstrip().endswith("}"):
                statement = ""
        depth += code.count("{") - code.count("}")
    return out


def settings(root, name="FitOptions", prefix=""):
    paths = []
    for type_name, member in members(root, name):
        if type_name in STRUCTS:
            paths += settings(root, type_name, prefix + member + ".")
        else:
            paths.append(prefix + member)
    return paths


def table(root):
    """setting -> (flags, properties) from docs/options.md, and the listed non-setting flags."""
    rows, plain_flags = {}, set()
    for line in open(os.path.join(root, "docs/options.md")):
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 4 and cells[0].startswith("`") and not cells[0].startswith("`--"):
            setting = cells[0].strip("`")
            flags = set(re.findall(r"--[a-z0-9-]+", cells[2]))
            props = set(re.findall(r"`([a-z_][a-z0-9_]*)`", cells[3]))
            if setting in rows:
                sys.exit(f"check_options: docs/options.md lists {setting} twice")
            rows[setting] = (flags, props)
        elif len(cells) == 2 and cells[0].startswith("`--"):
            plain_flags |= set(re.findall(r"--[a-z0-9-]+", cells[0]))
    return rows, plain_flags


def main():
    root, binary, pythonpath = sys.argv[1:4]
    problems = []
    declared = settings(root)
    rows, plain_flags = table(root)
    for path in declared:
        if path not in rows:
            problems.append(f"setting {path} is not in docs/options.md")
    for path in rows:
        if path not in declared:
            problems.append(f"docs/options.md lists {path}, which FitOptions does not have")
    help_text = subprocess.run([binary, "fit", "--help"], capture_output=True, text=True).stdout
    help_flags = set(re.findall(r"(?<![\w-])--[a-z0-9][a-z0-9-]*", help_text)) - {"--help"}
    table_flags = set().union(*(f for f, _ in rows.values())) if rows else set()
    for flag in sorted(table_flags | plain_flags):
        if flag not in help_flags:
            problems.append(f"docs/options.md names {flag}, which `levgp fit --help` lacks")
    for flag in sorted(help_flags - table_flags - plain_flags):
        problems.append(f"`levgp fit --help` has {flag}, which docs/options.md does not list")
    script = ("import levgp, inspect; print(' '.join(n for n, v in vars(levgp.Options).items() "
              "if isinstance(v, property)))")
    env = dict(os.environ, PYTHONPATH=pythonpath)
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                            env=env)
    if result.returncode != 0:
        problems.append("levgp.Options could not be read: " + result.stderr.strip()[-300:])
    else:
        properties = set(result.stdout.split())
        table_props = set().union(*(p for _, p in rows.values())) if rows else set()
        for prop in sorted(table_props - properties):
            problems.append(f"docs/options.md names levgp.Options.{prop}, which does not exist")
        for prop in sorted(properties - table_props):
            problems.append(f"levgp.Options.{prop} is not in docs/options.md")
    for line in problems:
        print("check_options: " + line)
    if problems:
        return 1
    print(f"check_options: {len(declared)} settings, {len(table_flags)} flags and "
          f"{len(set().union(*(p for _, p in rows.values())))} properties agree")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""levgp as a Python user installs it (issue 35): `pip install .` into a fresh virtual environment,
and the wheel of `python3 -m build`.

Run by ctest (python_pip_install, python_wheel) as
    LEVGP_PACKAGE_TREE=<clean copy> LEVGP_EXPECTED_VERSION=<CMake's PROJECT_VERSION> \
        /usr/bin/python3 -m pytest tests/python/test_packaging.py::test_pip_install
on a clean copy of the source tree (scripts/clean_copy.sh, the fixture python_package_tree). Both
build in that copy's build-pip/; the wheel test runs second and reuses the pip test's CMake build,
as a developer's second build would, so CI compiles the library for the package once.
"""
import json
import os
import pathlib
import subprocess
import sys
import sysconfig
import zipfile

import pytest

TREE = pathlib.Path(os.environ.get("LEVGP_PACKAGE_TREE", "."))
VERSION = os.environ.get("LEVGP_EXPECTED_VERSION")
EXTENSION = "levgp/_levgp" + sysconfig.get_config_var("EXT_SUFFIX")

pytestmark = pytest.mark.skipif(
    not VERSION or not (TREE / "pyproject.toml").exists(),
    reason="LEVGP_PACKAGE_TREE and LEVGP_EXPECTED_VERSION not set")


def run(command, cwd, **kwargs):
    """Runs a command in a clean environment; on failure the assertion shows its output."""
    env = dict(os.environ, PIP_DISABLE_PIP_VERSION_CHECK="1")
    # The build tree's package must not be what the installed interpreter imports.
    env.pop("PYTHONPATH", None)
    env.update(kwargs.pop("env", {}))
    proc = subprocess.run([str(part) for part in command], cwd=cwd, env=env,
                          capture_output=True, text=True, **kwargs)
    assert proc.returncode == 0, (
        f"{command} exited {proc.returncode}\n--- stdout\n{proc.stdout[-8000:]}"
        f"\n--- stderr\n{proc.stderr[-8000:]}")
    return proc.stdout


def docs_first_example():
    """The first Python block of docs/python.md (section 2: fit, predict, score)."""
    text = (TREE / "docs" / "python.md").read_text()
    return text.split("```python\n", 1)[1].split("```", 1)[0]


def site_listing(site):
    """Every path under site-packages, less the bytecode that running pip leaves in its folders."""
    return sorted(str(path.relative_to(site)) for path in site.rglob("*")
                  if "__pycache__" not in path.parts or path.relative_to(site).parts[0] == "levgp")


def test_pip_install(tmp_path):
    venv = tmp_path / "venv"
    run([sys.executable, "-m", "venv", "--system-site-packages", venv], cwd=tmp_path)
    python = venv / "bin" / "python"
    where = "import sysconfig; print(sysconfig.get_path('platlib'))"
    site = pathlib.Path(run([python, "-c", where], cwd=tmp_path).strip())
    before = site_listing(site)

    # The command docs/python.md gives. PIP_NO_INDEX: everything must come from Debian's packages,
    # so a dependency that pip would download fails here at once.
    run([python, "-m", "pip", "install", "--no-build-isolation", "."], cwd=TREE,
        env={"PIP_NO_INDEX": "1"})

    installed = set(site_listing(site)) - set(before)
    assert {"levgp/__init__.py", EXTENSION} <= installed, sorted(installed)

    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    report = run([python, "-c", docs_first_example() + """
import importlib.metadata, json, levgp, levgp.sklearn
print(json.dumps({"file": levgp.__file__, "sklearn": levgp.sklearn.__file__,
                  "version": levgp.__version__, "library": levgp.version(),
                  "metadata": importlib.metadata.version("levgp"),
                  "flagged": np.flatnonzero(gp.outlier_mask_).tolist()}))
"""], cwd=elsewhere, env={"MPLBACKEND": "Agg"})
    found = json.loads(report.splitlines()[-1])
    assert found["file"].startswith(str(site)), found["file"]
    assert found["sklearn"].startswith(str(site)), found["sklearn"]
    assert found["version"] == found["library"] == found["metadata"] == VERSION, found
    cli = os.environ.get("LEVGP_CLI")
    if cli:  # the command line of the same build says the same
        assert run([cli, "--version"], cwd=elsewhere).strip() == VERSION
    # The example corrupts every tenth reading; those and only those are flagged.
    assert found["flagged"] == list(range(0, 150, 10)), found["flagged"]

    run([python, "-m", "pip", "uninstall", "--yes", "levgp"], cwd=elsewhere)
    assert site_listing(site) == before
    proc = subprocess.run([python, "-c", "import levgp"], cwd=elsewhere, capture_output=True)
    assert proc.returncode != 0


def wheel_problems(names):
    """What is wrong with a wheel's file list: each missing or unexpected file, one line each."""
    dist_info = f"levgp-{VERSION}.dist-info"
    expected = {f"levgp/{source.name}" for source in (TREE / "python" / "levgp").glob("*.py")}
    expected |= {EXTENSION}
    expected |= {f"{dist_info}/{name}" for name in ("METADATA", "WHEEL", "RECORD", "top_level.txt",
                                                    "LICENSE")}
    return ([f"missing: {name}" for name in sorted(expected - set(names))]
            + [f"unexpected: {name}" for name in sorted(set(names) - expected)])


def test_wheel(tmp_path):
    out = tmp_path / "dist"
    run([sys.executable, "-m", "build", "--wheel", "--no-isolation", "--outdir", out], cwd=TREE)
    wheels = sorted(out.iterdir())
    platform = sysconfig.get_platform().replace("-", "_").replace(".", "_")
    python_tag = f"cp{sys.version_info.major}{sys.version_info.minor}"
    assert [wheel.name for wheel in wheels] == [
        f"levgp-{VERSION}-{python_tag}-{python_tag}-{platform}.whl"]

    with zipfile.ZipFile(wheels[0]) as wheel:
        names = wheel.namelist()
        metadata = wheel.read(f"levgp-{VERSION}.dist-info/METADATA").decode()
        wheel.extractall(tmp_path / "unpacked")
    assert wheel_problems(names) == []
    # The check itself sees a build leftover and a missing extension.
    assert wheel_problems(names + ["levgp/CMakeFiles/levgp_python.dir/levgp_module.cc.o"])
    assert wheel_problems([name for name in names if name != EXTENSION])
    assert f"\nVersion: {VERSION}\n" in metadata
    assert "\nRequires-Dist: numpy\n" in metadata

    # One self-contained module: no RPATH into the tree it was built in, every library found.
    extension = tmp_path / "unpacked" / EXTENSION
    dynamic = run(["readelf", "-d", extension], cwd=tmp_path)
    assert "RPATH" not in dynamic and "RUNPATH" not in dynamic, dynamic
    libraries = run(["ldd", extension], cwd=tmp_path)
    assert "not found" not in libraries and str(TREE) not in libraries, libraries
    imported = run([sys.executable, "-c", "import levgp; print(levgp.__file__, levgp.__version__)"],
                   cwd=tmp_path, env={"PYTHONPATH": str(tmp_path / "unpacked")})
    assert imported.split() == [str(tmp_path / "unpacked" / "levgp" / "__init__.py"), VERSION]

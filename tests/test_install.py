"""The wheel installs one import name, ships its scenario, and runs outside the checkout.

Builds the wheel from a copy of the source tree (non-editable), installs it with
``--no-deps`` into a fresh venv whose dependencies come from the test's own
environment (a ``.pth`` file naming this interpreter's site-packages, so the test
does not download casadi, rerun-sdk, ... again), lists the installed files, and runs
the console script from a temporary directory.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import site
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run(cmd, cwd, env=None, timeout=600) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=timeout)


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """(venv, record): a fresh venv with the wheel installed, and its RECORD lines."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(
        ".git", ".venv", "logs", "build", "*.egg-info", "__pycache__", ".hypothesis",
        ".pytest_cache", ".ruff_cache", ".cache-posforce"))
    dist = tmp / "dist"
    proc = _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(dist),
                 str(src)], cwd=tmp)
    assert proc.returncode == 0, proc.stderr[-2000:]
    wheels = list(dist.glob("posforce-*.whl"))
    assert len(wheels) == 1, wheels
    venv = tmp / "venv"
    proc = _run([sys.executable, "-m", "venv", "--without-pip", str(venv)], cwd=tmp)
    assert proc.returncode == 0, proc.stderr
    purelib = Path(_run([str(venv / "bin" / "python"), "-c",
                         "import sysconfig; print(sysconfig.get_path('purelib'))"],
                        cwd=tmp).stdout.strip())
    # the dependencies: this environment's site-packages, after the venv's own
    deps = [p for p in [*site.getsitepackages(), sysconfig.get_path("purelib")]
            if Path(p).is_dir()]
    (purelib / "_posforce_test_deps.pth").write_text("\n".join(dict.fromkeys(deps)) + "\n")
    proc = _run([sys.executable, "-m", "pip", "--python", str(venv / "bin" / "python"),
                 "install", "--no-deps", "-q", str(wheels[0])], cwd=tmp)
    if proc.returncode != 0 and "no such option: --python" in proc.stderr:
        proc = _run([sys.executable, "-m", "pip", "install", "--no-deps", "-q",
                     "--prefix", str(venv), str(wheels[0])], cwd=tmp)
    assert proc.returncode == 0, proc.stderr[-2000:]
    record = next(purelib.glob("posforce-*.dist-info")) / "RECORD"
    return venv, purelib, record.read_text().splitlines()


def test_the_wheel_installs_only_the_posforce_package_its_dist_info_and_the_script(installed):
    venv, purelib, record = installed
    files = [line.split(",")[0] for line in record if line]
    tops = {f.split("/")[0] for f in files}
    script = [f for f in files if f.startswith("..")]
    assert all(f.endswith("bin/posforce") for f in script), script
    assert tops - {".."} == {"posforce", next(t for t in tops if t.endswith(".dist-info"))}
    for sub in ("blocks", "derivation", "simulation", "recording", "report", "verification"):
        assert f"posforce/{sub}/__init__.py" in files, sub
    assert "posforce/scenarios/paper.toml" in files
    assert not any("tests/" in f for f in files)


def _outside_env() -> dict[str, str]:
    """The environment of a command of the installed package: not this tree's path."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "POSFORCE_DEBUG")}
    env["MPLBACKEND"] = "Agg"
    return env


@pytest.fixture(scope="module")
def verified(installed, tmp_path_factory):
    """``posforce verify --json`` of the installed package, run outside the checkout (the
    suite's only run of the command: the paper check derives the model and its mutants,
    tens of seconds)."""
    venv, _, _ = installed
    cwd = tmp_path_factory.mktemp("verify")
    return _run([str(venv / "bin" / "posforce"), "verify", "--json"], cwd=cwd,
                env=_outside_env(), timeout=900)


def test_the_installed_package_verifies_and_simulates_outside_the_checkout(installed, verified,
                                                                           tmp_path):
    venv, purelib, _ = installed
    env = _outside_env()
    exe = str(venv / "bin" / "posforce")
    where = _run([str(venv / "bin" / "python"), "-c",
                  "import posforce, posforce.blocks.plant as p; print(posforce.__file__);"
                  "print(p.__file__)"], cwd=tmp_path, env=env)
    assert where.returncode == 0, where.stderr
    assert all(line.startswith(str(purelib)) for line in where.stdout.split()), where.stdout

    assert verified.returncode == 0, verified.stderr[-2000:]
    assert isinstance(json.loads(verified.stdout), list)

    # a short run of the shipped scenario: the default scenario is the packaged file
    proc = _run([exe, "simulate", "--case", "nonadaptive", "--out", "out", "--no-figures",
                 "--json"], cwd=tmp_path, env=env, timeout=900)
    assert proc.returncode == 0, proc.stderr[-2000:]
    shipped = (purelib / "posforce" / "scenarios" / "paper.toml").read_bytes()
    assert shipped == (ROOT / "scenarios" / "paper.toml").read_bytes()
    recording = tmp_path / "out" / "nonadaptive.rrd"
    assert recording.exists()
    inspect = _run([str(venv / "bin" / "python"), "-c",
                    "import sys; from posforce.recording.reader import read_recording;"
                    "t, s, st = read_recording(sys.argv[1]);"
                    "sys.stdout.write(st['scenario_text'])", str(recording)],
                   cwd=tmp_path, env=env)
    assert inspect.returncode == 0, inspect.stderr
    assert hashlib.sha256(inspect.stdout.encode()).digest() == hashlib.sha256(shipped).digest()


def test_a_missing_packaged_scenario_is_an_error_not_a_silent_fallback(monkeypatch, tmp_path):
    from importlib import resources

    from posforce.errors import ScenarioError
    from posforce.simulation import scenario as scenario_module

    real_files = resources.files
    monkeypatch.setattr(resources, "files", lambda pkg: tmp_path if pkg == "posforce.scenarios"
                        else real_files(pkg))
    with pytest.raises(ScenarioError, match=r"paper\.toml: cannot read the packaged file"):
        scenario_module.load_scenario()
    monkeypatch.undo()
    assert scenario_module.load_scenario().source_text == (
        ROOT / "scenarios" / "paper.toml").read_text(encoding="utf-8")


def test_verify_json_lists_the_paper_check(verified):
    # the command's output, checked here on the installed package (moved from
    # tests/test_cli.py: one run of the command for both)
    proc = verified
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    rows = json.loads(proc.stdout)
    assert isinstance(rows, list) and rows
    keys = {"equation", "entry", "printed", "derived", "verdict", "correction", "kind",
            "model_independent", "by_construction"}
    for row in rows:
        assert isinstance(row, dict) and set(row) == keys, row
        assert row["verdict"] in ("agrees", "differs"), row
        assert row["kind"] in ("printed entry", "printed statement", "derived check"), row
        assert row["model_independent"] in (True, False), row
    q11 = [row for row in rows if row["entry"] == "Q11"]
    assert len(q11) == 1
    assert q11[0]["verdict"] == "differs"
    assert q11[0]["printed"] == "m1 + m2" and q11[0]["derived"] == "m1 + m2 + mc"
    assert q11[0]["correction"]
    assert q11[0]["kind"] == "printed entry" and q11[0]["model_independent"] is False
    independent = {(r["equation"], r["entry"]) for r in rows if r["model_independent"]}
    assert ("23", "Z") in independent and ("40", "Q11") not in independent

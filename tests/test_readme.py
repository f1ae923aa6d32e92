"""The README's Python-API example runs as printed, and the README stays self-contained."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"


def _python_api_example() -> str:
    text = README.read_text(encoding="utf-8")
    section = text.split("### Python API", 1)[1]
    match = re.search(r"```python\n(.*?)```", section, flags=re.S)
    assert match, "no python block under ### Python API"
    return match.group(1)


def test_the_readme_python_example_runs_as_printed(tmp_path):
    code = _python_api_example()
    env = dict(os.environ, MPLBACKEND="Agg")
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [env.get("PYTHONPATH")])])
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    status, samples, _ = lines[0].split()
    assert status == "completed" and int(samples) == 101
    assert lines[1] == "['e[0]', 'e[1]', 'e[2]']"  # as the comment in the README says
    assert float(lines[2]) < 1e-6  # "the two agree"
    assert list(tmp_path.iterdir()) == []  # the example writes nothing


def test_the_readme_points_nowhere_outside_the_repository():
    for path in (README, ROOT / "docs" / "conventions.md", ROOT / "scenarios" / "paper.toml"):
        text = path.read_text(encoding="utf-8")
        assert "../shared" not in text and "shared/" not in text, path
        assert "CONVENTIONS.md" not in text, path
    for link in re.findall(r"\]\(([^)#]+)\)", README.read_text(encoding="utf-8")):
        if "://" not in link:
            assert (ROOT / link).exists(), link

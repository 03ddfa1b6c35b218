"""The README is a contract: its shell, C and Python snippets run as written, against the files its commands write.

The snippets are extracted from README.md here, so the two cannot drift. They run in a temporary folder
``work/`` next to a link ``shared`` → ../shared, so the README's ``../shared/data/...`` paths resolve as
in a checkout; the installed ``fitkit`` command runs as a subprocess. Skipped, and why: the two
``pip install`` commands (this suite runs inside that installation) and ``pytest`` itself.
"""

import os
import pathlib
import re
import shutil
import subprocess
import sys

import pytest

from .conftest import SHARED_DATA

README = pathlib.Path(__file__).resolve().parents[1] / "README.md"
FITKIT = shutil.which("fitkit")


def snippets(lang: str) -> list[str]:
    return re.findall(rf"^```{lang}\n(.*?)^```", README.read_text(encoding="utf-8"), flags=re.S | re.M)


def _without_install(block: str) -> str | None:
    """A shell block with its leading ``python3 -m pip install … &&`` removed; None for the test command."""
    if "pytest" in block:
        return None
    return re.sub(r"python3 -m pip install [^&]*&&\s*", "", block)


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    if FITKIT is None:
        pytest.skip("the fitkit command is not on PATH (pip install -e .)")
    if not (SHARED_DATA / "cornell" / "garnet_red.brdf").is_file():
        pytest.skip(f"Cornell data not found at {SHARED_DATA} (set FITKIT_SHARED_DATA to the shared/data folder)")
    root = tmp_path_factory.mktemp("readme")
    (root / "shared").mkdir()
    (root / "shared" / "data").symlink_to(SHARED_DATA, target_is_directory=True)
    (root / "work").mkdir()
    return root / "work"


def _bash(script: str, cwd) -> subprocess.CompletedProcess:
    return subprocess.run(["bash", "-euo", "pipefail", "-c", script], cwd=cwd, capture_output=True, text=True,
                          env=dict(os.environ, PATH=f"{pathlib.Path(FITKIT).parent}:{os.environ['PATH']}"),
                          timeout=900)


def test_the_readme_has_its_snippets():
    shell, c, python = snippets("sh"), snippets("c"), snippets("python")
    assert len(shell) >= 3 and len(c) == 1 and len(python) == 1
    assert any("fitkit fit $M" in b for b in shell)


@pytest.fixture(scope="module")
def five_minutes(work):
    """The "Five minutes with a real measurement" block, every command, as written."""
    block = next(b for b in snippets("sh") if "fitkit fit $M" in b)
    proc = _bash(block, work)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return work


def test_shell_snippets_run_as_written(five_minutes):
    for name in ("garnet.json", "garnet.h", "garnet.glsl", "garnet.hlsl", "garnet.exr", "garnet-report/index.html"):
        assert (five_minutes / name).is_file(), name
    assert "garnet_eval" in (five_minutes / "garnet.hlsl").read_text()
    for block in snippets("sh"):
        script = _without_install(block)
        if script is None or "fitkit fit $M" in block or "fitkit render" in block:
            continue
        proc = _bash(script, five_minutes)
        assert proc.returncode == 0, (script, proc.stderr[-2000:])
    assert (five_minutes / "fitkit-demo" / "report" / "index.html").is_file()
    for name in ("params.exr", "fit.exr", "model.json", "template.json"):  # the capture block
        assert (five_minutes / "capture-maps" / name).is_file(), name


@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not found on PATH")
def test_c_snippet_compiles_and_runs_against_the_exported_header(five_minutes):
    (src,) = snippets("c")
    (five_minutes / "readme.c").write_text(src)
    proc = subprocess.run(["gcc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-O2", "readme.c", "-o", "readme", "-lm"],
                          cwd=five_minutes, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert subprocess.run(["./readme"], cwd=five_minutes).returncode == 0


def test_python_snippet_runs_as_written(work):
    (src,) = snippets("python")
    proc = subprocess.run([sys.executable, "-c", src], cwd=work, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert (work / "cayman.json").is_file() and "cayman_eval" in (work / "cayman.h").read_text()


def test_mitsuba_snippet_runs_as_written(five_minutes):
    """The Mitsuba block (export the plugin, render the sphere, load the plugin in Mitsuba), as written."""
    from tests.test_mitsuba import _SKIP

    if _SKIP is not None:
        pytest.skip(_SKIP)
    (block,) = [b for b in snippets("sh") if "fitkit render" in b]
    proc = _bash(block, five_minutes)
    assert proc.returncode == 0, (block, proc.stderr[-2000:])
    assert (five_minutes / "garnet-sphere.exr").is_file() and (five_minutes / "garnet-sphere.png").is_file()
    assert "FitkitBSDF[garnet_bsdf]" in proc.stdout

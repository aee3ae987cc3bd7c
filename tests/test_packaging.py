"""The package as a newcomer meets it: a wheel built from this tree, installed into a fresh virtual
environment outside the repository (not editable), run from another folder."""

from __future__ import annotations

import os
import site
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from tests.utils.server import free_port

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Path:
    """A fresh venv with the wheel installed; its dependencies are borrowed from this environment (a .pth
    line) rather than downloaded again: what is tested is the wheel itself."""
    base = tmp_path_factory.mktemp("wheel")
    dist = base / "dist"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(dist), str(REPO)],
                   check=True, cwd=base)  # fmt: skip
    (wheel,) = dist.glob("wildcross_viewer-*.whl")
    venv = base / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    python = venv / "bin" / "python"
    subprocess.run([str(python), "-m", "pip", "install", "-q", "--no-deps", str(wheel)], check=True, cwd=base)
    own = Path(subprocess.check_output([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                                       text=True).strip())  # fmt: skip
    (own / "borrowed-dependencies.pth").write_text("\n".join(site.getsitepackages()) + "\n")
    return venv


def _run(venv: Path, *args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    return subprocess.run([str(venv / "bin" / "wildcross-viewer"), *args], cwd=cwd, env=env, text=True,
                          capture_output=True, timeout=120)  # fmt: skip


@pytest.mark.slow
def test_the_installed_package_is_the_wheel_not_this_tree(installed, tmp_path):
    show = "import wildcross_viewer, pathlib; print(pathlib.Path(wildcross_viewer.__file__).parent)"
    where = subprocess.check_output([str(installed / "bin" / "python"), "-c", show], cwd=tmp_path, text=True).strip()
    assert "site-packages" in where and not where.startswith(str(REPO))
    pages = Path(where) / "static"
    assert {p.name for p in (REPO / "static").iterdir() if p.suffix != ".py" and p.is_file()} <= {
        p.name for p in pages.iterdir()
    }, "every page, script and style of the top-level static/ ships inside the wheel"


def test_the_package_list_is_what_is_there():
    """pyproject lists the packages (the pages are mapped in from static/): none forgotten, none extra."""
    import tomllib

    from setuptools import find_packages

    tool = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]
    found = find_packages(where=str(REPO), include=["wildcross_viewer*"])
    assert sorted(tool["packages"]) == sorted([*found, "wildcross_viewer.static"])
    assert tool["package-dir"] == {"wildcross_viewer.static": "static"} and (REPO / "static" / "__init__.py").is_file()


@pytest.mark.slow
def test_without_a_dataset_it_says_how_to_get_one(installed, tmp_path):
    for command in (["info"], ["serve"]):
        r = _run(installed, *command, cwd=tmp_path)
        assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
        assert "no bundled sample" in r.stderr and "make-sample DIR" in r.stderr, r.stderr


@pytest.mark.slow
def test_the_wheel_serves_pages_images_and_the_3d_view_from_another_folder(installed, tmp_path, sample_root):
    port = free_port()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    proc = subprocess.Popen(
        [str(installed / "bin" / "wildcross-viewer"), "serve", str(sample_root), "--port", str(port),
         "--db", str(tmp_path / "qa.sqlite3"), "--log-level", "warning"],
        cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 90
        while True:
            try:
                if httpx.get(f"{url}/api/health", timeout=1).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            assert proc.poll() is None and time.monotonic() < deadline, proc.stdout.read() if proc.stdout else ""
            time.sleep(0.2)
        wanted = {
            "/": "text/html",
            "/eval": "text/html",
            "/static/app.js": "text/javascript",
            "/api/sequences/V-01/frames/0/rgb": "image/png",
            "/viser/": "text/html",
        }
        for path, media in wanted.items():
            r = httpx.get(url + path, timeout=30)
            assert r.status_code == 200, f"{path}: {r.status_code}"
            assert r.headers["content-type"].startswith(media), f"{path}: {r.headers['content-type']}"
    finally:
        proc.terminate()
        proc.wait(20)
    assert (tmp_path / "qa.sqlite3").is_file(), "a plain --db path is a SQLite file"

"""An annotation is a function of its inputs and settings only: the same bytes whatever the worker count,
the order the frames are done in, an interruption, a warm or cold cache, or the BLAS kernel the CPU picks.
The committed sample is the reference: its files were written by ``annotate`` with the defaults."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from wildcross_viewer.annotate import AnnotationParams, annotate_frame
from wildcross_viewer.dataset import open_dataset

SEQUENCE = "V-02"


def _annotate(root: Path, cache: Path, *args: str, env: dict[str, str] | None = None) -> subprocess.Popen[bytes]:
    command = [sys.executable, "-m", "wildcross_viewer.cli", "annotate", str(root), "--sequence", SEQUENCE, *args]
    environment = {**os.environ, "WILDCROSS_CACHE": str(cache), **(env or {})}

    def child() -> None:
        # Ctrl-C must reach it however this suite was started: a shell's background job inherits SIGINT
        # ignored, and Python then keeps ignoring it.
        signal.signal(signal.SIGINT, signal.SIG_DFL)

    return subprocess.Popen(command, env=environment, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            preexec_fn=child)  # fmt: skip


def _outputs(root: Path) -> dict[str, bytes]:
    seq = root / SEQUENCE
    return {f"{d}/{p.name}": p.read_bytes() for d in ("depth", "normals") for p in sorted((seq / d).glob("*.png"))}


def _copy_without_annotations(sample_root: Path, dest: Path) -> Path:
    shutil.copytree(sample_root, dest)
    for d in ("depth", "normals"):
        shutil.rmtree(dest / SEQUENCE / d)
    return dest


@pytest.mark.slow
def test_an_interrupted_run_resumed_elsewhere_writes_what_a_straight_run_writes(sample_root, tmp_path):
    committed = _outputs(sample_root)
    straight = _copy_without_annotations(sample_root, tmp_path / "straight")
    run = _annotate(straight, tmp_path / "cache-straight", "--workers", "2")
    assert run.wait(timeout=600) == 0, run.stderr.read().decode() if run.stderr else ""

    resumed = _copy_without_annotations(sample_root, tmp_path / "resumed")
    first = _annotate(resumed, tmp_path / "cache-resumed", "--workers", "2")
    depth = resumed / SEQUENCE / "depth"
    deadline = time.monotonic() + 600
    while first.poll() is None and not any(depth.glob("*.png")) and time.monotonic() < deadline:
        time.sleep(0.02)  # until the first frames are written: then Ctrl-C, mid-run
    first.send_signal(signal.SIGINT)
    first.wait(timeout=120)
    written = len(list(depth.glob("*.png")))
    # The rest: one process instead of two (other chunks, another order), the map cache warm, and the
    # BLAS kernel of an older CPU (no fused multiply-add): none of it may change a byte.
    second = _annotate(resumed, tmp_path / "cache-resumed", "--workers", "1", env={"OPENBLAS_CORETYPE": "Prescott"})
    assert second.wait(timeout=600) == 0, second.stderr.read().decode() if second.stderr else ""

    assert 0 < written < len(committed) // 2, f"the first run was stopped after {written} files, not mid-run"
    for name, data in _outputs(straight).items():
        assert data == committed[name], f"straight run: {name} differs from the committed file"
    outputs = _outputs(resumed)
    assert outputs.keys() == committed.keys()
    for name, data in outputs.items():
        assert data == committed[name], f"interrupted and resumed run: {name} differs from the committed file"


def test_ghpr_threads_change_nothing(sample_root):
    seq = open_dataset(sample_root).sequences[SEQUENCE]
    params = AnnotationParams()
    for i in (0, 20, 40):
        one, four = (annotate_frame(seq, i, params=params, threads=t) for t in (1, 4))
        assert np.array_equal(one.depth, four.depth) and np.array_equal(one.normals, four.normals), f"frame {i}"

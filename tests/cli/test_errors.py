"""The command line as a newcomer meets it: a mistake is one line naming what was wrong and what to do,
exit status 2, never a traceback; ``--help`` imports none of the heavy libraries."""

from __future__ import annotations

import subprocess
import sys

import pytest

from tests.utils.fixtures import write_sequence
from wildcross_viewer.cli import COMMANDS, main

HEAVY = ("open3d", "viser", "faiss", "cv2", "scipy", "sqlalchemy", "fastapi", "uvicorn", "matplotlib")


def _names() -> list[str]:
    import importlib

    return [importlib.import_module(f"wildcross_viewer.cli.{m}").NAME for m in COMMANDS]


@pytest.mark.parametrize("argv", [["--help"], *[[n, "--help"] for n in _names()], ["eval", "vpr", "--help"]])
def test_help_imports_nothing_heavy(argv):
    probe = (
        "import sys\n"
        "from wildcross_viewer.cli import main\n"
        "try:\n"
        f"    main({argv!r})\n"
        "except SystemExit:\n"
        "    pass\n"
        f"print('loaded:' + ','.join(m for m in {HEAVY!r} if m in sys.modules), file=sys.stderr)\n"
    )
    err = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stderr
    loaded = err.strip().splitlines()[-1].removeprefix("loaded:")
    assert loaded == "", f"{' '.join(argv)} imported {loaded}"


@pytest.fixture()
def places(tmp_path):
    afile = tmp_path / "afile.txt"
    afile.write_text("not a dataset")
    empty = tmp_path / "empty"
    empty.mkdir()
    return {"FILE": str(afile), "EMPTY": str(empty), "MISSING": str(tmp_path / "nowhere")}


CASES = [
    (["describe", "MISSING", "--method", "scancontext", "--out", "OUT"], "no such folder"),
    (["serve", "MISSING"], "no such folder"),
    (["info", "MISSING"], "no such folder"),
    (["annotators", "add"], "needs a NAME"),
    (["annotators", "revoke"], "needs a NAME"),
    (["make-sample", "FILE"], "is a file"),
    (["annotate", "FILE"], "is a file"),
    (["annotate", "EMPTY"], "holds no WildCross sequence"),
    (["describe", "FILE", "--method", "scancontext", "--out", "OUT"], "is a file"),
    (["serve", "FILE"], "is a file"),
    (["serve", "EMPTY"], "holds no WildCross sequence"),
    (["info", "FILE"], "is a file"),
    (["info", "EMPTY"], "holds no WildCross sequence"),
    (["eval", "lpr", "EMPTY", "--query", "V-01", "--descriptors", "OUT"], "holds no WildCross sequence"),
]


@pytest.mark.parametrize(("argv", "said"), CASES, ids=[" ".join(a) for a, _ in CASES])
def test_a_mistake_is_one_line_and_status_2(argv, said, places, tmp_path, capsys):
    argv = [places.get(a, str(tmp_path / "out") if a == "OUT" else a) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and said in err and len(err.splitlines()) == 1, err
    assert "Traceback" not in err


def test_a_plain_db_path_is_a_sqlite_file(tmp_path, capsys):
    db = tmp_path / "team" / "qa.db"
    assert main(["annotators", "add", "ann", "--db", str(db)]) == 0
    assert db.is_file()
    assert main(["annotators", "list", "--db", str(db)]) == 0
    assert "ann" in capsys.readouterr().out


def test_info_deep_on_the_sample_finds_nothing_wrong(sample_root, capsys):
    """Truth is kept for every 10th frame of the sample: the others have none, which is no error."""
    assert main(["info", str(sample_root), "--deep", "--no-map"]) == 0
    out = capsys.readouterr().out
    assert "No problems found." in out and "depth_gt file is missing" not in out


def test_a_copy_with_a_file_for_a_sequence_folder_still_opens(tmp_path):
    write_sequence(tmp_path / "V-01")
    (tmp_path / "notes.txt").write_text("about this copy")
    assert main(["info", str(tmp_path), "--no-map"]) == 0


def test_eval_cmpr_on_the_sample_says_which_option_makes_it_run(sample_root, tmp_path, capsys):
    """The benchmark's CMPR skips each query sequence's first 900 frames: the sample has 107."""
    out = tmp_path / "silhouette"
    assert main(["describe", str(sample_root), "--method", "silhouette", "--out", str(out), "--sequence", "V-01",
                 "--sequence", "V-02"]) == 0  # fmt: skip
    args = ["eval", "cmpr", str(sample_root), "--query", "V-01", "--database", "V-02", "--no-store",
            "--query-descriptors", str(out / "frames"), "--database-descriptors", str(out / "submaps")]  # fmt: skip
    capsys.readouterr()
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert "skipping its first 900" in err and "try --skip-first 0" in err and len(err.splitlines()) == 1, err
    assert main([*args, "--skip-first", "0"]) == 0


def test_serve_refuses_to_start_without_its_pages(sample_root, tmp_path, monkeypatch, capsys):
    """An installation that lost its web pages would answer 404 to every page while saying "open …"."""
    monkeypatch.setenv("WILDCROSS_STATIC", str(tmp_path / "no-pages"))
    assert main(["serve", str(sample_root), "--db", str(tmp_path / "qa.db"), "--no-3d"]) == 2
    err = capsys.readouterr().err.strip()
    assert "has no web pages" in err and "reinstall" in err and len(err.splitlines()) == 1, err

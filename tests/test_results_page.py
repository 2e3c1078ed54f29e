"""The benchmarks' results pages name the code they measured: `benchmarks/_results_page`
writes the git commit into each page, marked when the code differs from it.

Checked on a throwaway git repository made here (one commit, then a change to a code
path, then a change elsewhere), so that the answer is known independently of this
checkout's state; and outside any repository.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))
import _results_page  # noqa: E402


def _git(repo: Path, *args: str) -> str:
    done = subprocess.run(
        ["git", "-C", str(repo), "-c", "user.name=t", "-c", "user.email=t@t", *args],
        capture_output=True, text=True, check=True,
    )  # fmt: skip
    return done.stdout.strip()


@pytest.fixture
def repo(tmp_path, monkeypatch):
    root = tmp_path / "repo"
    (root / "pushjax").mkdir(parents=True)
    (root / "pushjax" / "model.py").write_text("x = 1\n")
    (root / "notes.txt").write_text("a\n")
    _git(root, "init", "-q")
    _git(root, "add", ".")
    _git(root, "commit", "-q", "-m", "one")
    monkeypatch.setattr(_results_page, "ROOT", root)
    return root


def test_commit_is_head_and_says_when_the_code_changed(repo):
    head = _git(repo, "rev-parse", "HEAD")
    assert _results_page.commit() == head[:12]
    # A file outside the code paths (a results page, a note) changes nothing.
    (repo / "notes.txt").write_text("b\n")
    assert _results_page.commit() == head[:12]
    (repo / "pushjax" / "model.py").write_text("x = 2\n")
    assert _results_page.commit() == f"{head[:12]} with uncommitted changes"


def test_outside_git_the_commit_is_unknown(tmp_path, monkeypatch):
    monkeypatch.setattr(_results_page, "ROOT", tmp_path)  # no repository here or above
    monkeypatch.setenv("GIT_CEILING_DIRECTORIES", str(tmp_path.parent))
    assert _results_page.commit() == "unknown"


def test_the_page_carries_the_commit(repo, tmp_path):
    info = {"cpu": "CPU", "cores": "2", "device": "1 × cpu (cpu)", "date": "today",
            "load": "", "software": "s", "commit": _results_page.commit()}  # fmt: skip
    path = _results_page.write_page("demo", "Demo", [("Part", "text")], info=info,
                                    argv=["demo.py"], directory=tmp_path / "out")  # fmt: skip
    text = path.read_text()
    front = text.split("---\n")[1]
    assert f'commit: "{info["commit"]}"' in front.splitlines()
    assert f"| commit | {info['commit']} |" in text

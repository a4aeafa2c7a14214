"""The error examples in the README and docs/exit-status.md are what evsim prints today.

Each example block runs in a copy of the bad-input corpus at ``/tmp/bad_inputs``
(``cp -r tests/data/bad_inputs /tmp/ && cd /tmp/bad_inputs``). The test makes
that copy under its own temporary folder, runs every ``$ evsim ...`` line
in-process (``evsim.cli.main``), maps the folder back to ``/tmp`` and compares
the line the page shows with the line evsim writes to stderr, character for
character. An example whose message changed in the code fails here, so the pages
cannot show an older message form again.
"""

from __future__ import annotations

import itertools
import re
import shlex
import shutil
from pathlib import Path

import pytest

from evsim import cli

ROOT = Path(__file__).resolve().parents[2]
CORPUS = ROOT / "tests" / "data" / "bad_inputs"
PAGES = (ROOT / "README.md", ROOT / "docs" / "exit-status.md")
_BLOCK = re.compile(r"```text\n(.*?)```", re.DOTALL)
_SETUP = "$ cp -r tests/data/bad_inputs /tmp/ && cd /tmp/bad_inputs"


def _examples(page: Path) -> list[tuple[str, str]]:
    """(command, the error line shown after it) of every corpus example block of ``page``."""
    out = []
    for block in _BLOCK.findall(page.read_text(encoding="utf-8")):
        lines = block.splitlines()
        if not lines or lines[0] != _SETUP:
            continue
        for cmd, shown in itertools.pairwise(lines):
            if cmd.startswith("$ evsim ") and shown.startswith("evsim: "):
                out.append((cmd[2:], shown))
    return out


CASES = [(page, cmd, shown) for page in PAGES for cmd, shown in _examples(page)]


def test_both_pages_show_corpus_examples() -> None:
    """Guards the parser: a reworded setup line would silently leave nothing to check."""
    for page in PAGES:
        assert len(_examples(page)) >= 1, page.name
    assert len(CASES) >= 6


@pytest.mark.parametrize(
    ("page", "cmd", "shown"), CASES, ids=[f"{p.name}:{c}" for p, c, _ in CASES]
)
def test_an_example_prints_what_the_page_shows(
    page: Path,
    cmd: str,
    shown: str,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    base = tmp_path.resolve()
    work = base / "bad_inputs"
    shutil.copytree(CORPUS, work)
    monkeypatch.chdir(work)
    args = shlex.split(cmd)[1:]
    status = cli.main(args)
    err = capsys.readouterr().err.strip().replace(str(base), "/tmp")
    assert status == 2, err
    assert err == shown, f"{page.name} shows an old message for '{cmd}'"

"""Output folders that hold files evsim did not write (probe round).

The README promises that a run "leaves your own files alone". A run into a
folder that already held a ``results.json`` or ``report.html`` of the user's
own (not written by evsim, so in no ``.evsim-manifest.json``) replaced them
without a word. Such a file is now refused before anything runs, as another
scenario's results are: exit 2, one line naming it, nothing written;
``--force`` overwrites it.
"""

from __future__ import annotations

import os
from pathlib import Path

import evsim_process

SCENARIO = '[vehicle]\npreset = "e2o"\n[[runs]]\nid = "a"\ncycle = "nedc"\nstop = { laps = 1 }\n'
QUICK = ("--no-rrd", "--no-pdf", "-q")


def _evsim(root: Path, *args: str) -> tuple[int, str, str]:
    r = evsim_process.run_evsim(root, *args, env=dict(os.environ), timeout=180)
    return r.returncode, r.stdout, r.stderr


def _setup(root: Path, **own: str) -> Path:
    (root / "s.toml").write_text(SCENARIO, encoding="utf-8")
    out = root / "out"
    out.mkdir()
    for name, text in own.items():
        (out / name.replace("_", ".")).write_text(text, encoding="utf-8")
    return out


def test_a_results_json_evsim_did_not_write_is_not_overwritten(tmp_path: Path) -> None:
    out = _setup(tmp_path, results_json='{"mine": 1}\n')

    code, stdout, err = _evsim(tmp_path, "s.toml", "--out", "out", *QUICK, "--no-html")

    assert code == 2, err
    assert stdout == ""
    assert err == (
        "evsim: error: out: holds out/results.json, which no evsim run wrote (it is not "
        "in out/.evsim-manifest.json); expected --force to overwrite it, or another folder "
        "(--out, or scenario.name)\n"
    )
    assert sorted(p.name for p in out.iterdir()) == ["results.json"]
    assert (out / "results.json").read_text(encoding="utf-8") == '{"mine": 1}\n'


def test_a_report_evsim_did_not_write_is_refused_only_where_the_run_writes_one(
    tmp_path: Path,
) -> None:
    out = _setup(tmp_path, report_html="<p>my own report</p>\n")

    code, _, err = _evsim(tmp_path, "s.toml", "--out", "out", *QUICK)
    assert code == 2, err
    assert "holds out/report.html, which no evsim run wrote" in err
    # without the HTML report the run leaves it alone
    code, _, err = _evsim(tmp_path, "s.toml", "--out", "out", *QUICK, "--no-html")
    assert code == 0, err
    assert (out / "report.html").read_text(encoding="utf-8") == "<p>my own report</p>\n"
    assert (out / "results.json").is_file()
    # now the folder has a manifest, which does not list report.html: still refused
    code, _, err = _evsim(tmp_path, "s.toml", "--out", "out", *QUICK)
    assert code == 2, err
    assert (out / "report.html").read_text(encoding="utf-8") == "<p>my own report</p>\n"
    # --force overwrites it
    code, _, err = _evsim(tmp_path, "s.toml", "--out", "out", *QUICK, "--force")
    assert code == 0, err
    assert (out / "report.html").read_text(encoding="utf-8").startswith("<!DOCTYPE html>")


def test_evsims_own_outputs_are_replaced_run_after_run(tmp_path: Path) -> None:
    out = _setup(tmp_path)
    for _ in range(2):
        code, _, err = _evsim(tmp_path, "s.toml", "--out", "out", *QUICK, "--no-html")
        assert code == 0, err
    assert (out / "results.json").read_text(encoding="utf-8").startswith("{")

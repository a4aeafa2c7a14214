"""The user documentation cannot drift silently from the code.

* Every dotted name ``evsim.a.b.c`` that ``docs/model.md`` quotes resolves to a
  module attribute: a function renamed or moved in the code fails here, so
  the model reference names only what a reader can find.
* Every relative link in the README and in ``docs/`` points to a file of the
  repository: the calibration page once pointed to ``../shared/...``, outside it.
"""

from __future__ import annotations

import importlib
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
MODEL = ROOT / "docs" / "model.md"
_DOTTED = re.compile(r"`(evsim(?:\.[A-Za-z_]\w*)+)`")
_LINK = re.compile(r"\]\(([^)#\s]+)(?:#[^)]*)?\)")


def _resolve(dotted: str) -> object:
    """The object a dotted path names: the longest importable module, then attributes."""
    parts = dotted.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            obj: object = importlib.import_module(".".join(parts[:cut]))
        except ModuleNotFoundError:
            continue
        for name in parts[cut:]:
            obj = getattr(obj, name)  # AttributeError: the doc names what is not there
        return obj
    raise ModuleNotFoundError(dotted)


def _model_names() -> list[str]:
    return sorted(set(_DOTTED.findall(MODEL.read_text(encoding="utf-8"))))


def test_the_model_reference_names_functions_of_every_layer_it_describes() -> None:
    names = _model_names()
    # the page covers physics, the kernel and the walk: a page that lost its
    # references (or a regex that stopped matching) would pass the test below
    for package in ("evsim.physics.road_load", "evsim.physics.drivetrain", "evsim.physics.motor"):
        assert any(n.startswith(package + ".") for n in names), package
    for package in ("evsim.physics.braking", "evsim.physics.battery", "evsim.sim.engine"):
        assert any(n.startswith(package + ".") for n in names), package
    assert len(names) >= 40, len(names)


@pytest.mark.parametrize("dotted", _model_names())
def test_every_name_in_the_model_reference_exists(dotted: str) -> None:
    try:
        obj = _resolve(dotted)
    except (AttributeError, ModuleNotFoundError) as e:
        pytest.fail(f"docs/model.md names {dotted}, which the code does not have ({e})")
    assert obj is not None


def _docs() -> list[Path]:
    return [
        ROOT / "README.md",
        ROOT / "scenarios" / "README.md",
        *sorted((ROOT / "docs").glob("*.md")),
    ]


@pytest.mark.parametrize("page", _docs(), ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_point_into_the_repository(page: Path) -> None:
    text = page.read_text(encoding="utf-8")
    for target in _LINK.findall(text):
        if "://" in target or target.startswith("mailto:"):
            continue
        path = (page.parent / target).resolve()
        assert path.is_relative_to(ROOT), f"{page.name} links outside the repository: {target}"
        assert path.exists(), f"{page.name} links to a missing file: {target}"


@pytest.mark.parametrize("page", _docs(), ids=lambda p: str(p.relative_to(ROOT)))
def test_no_page_points_to_files_outside_the_repository(page: Path) -> None:
    """A path written in backticks may not leave the repository either (``../shared/...``)."""
    text = page.read_text(encoding="utf-8")
    assert "../shared/" not in text, page.name


def test_the_readme_lists_every_command() -> None:
    """The README's Commands block names each subcommand evsim has (``run`` as ``evsim SCENARIO.toml``)."""
    from evsim import cli

    text = (ROOT / "README.md").read_text(encoding="utf-8")
    block = text.split("## Commands", 1)[1].split("```text\n", 1)[1].split("```", 1)[0]
    listed = {line.split()[1] for line in block.splitlines() if line.startswith("evsim ")}
    assert "SCENARIO.toml" in listed
    assert "CYCLE.csv" in listed
    for command in cli.SUBCOMMANDS:
        if command != "run":
            assert command in listed, f"README's Commands block does not list 'evsim {command}'"


def test_the_scenario_readme_examples_are_scenarios_evsim_reads(tmp_path: Path) -> None:
    """Every key the scenario reference shows is one the reader knows, with a valid value.

    The top-level block and the ``[[runs]]`` block form one scenario; the logged-trip,
    the HVAC and the trip-notes examples are scenarios of their own. (The ``[[variations]]`` example
    names runs the others do not define, so it is not read here.)
    """
    from evsim.inputs.scenario import load_scenario

    text = (ROOT / "scenarios" / "README.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```toml\n(.*?)```", text, re.DOTALL)
    assert len(blocks) == 6, "the page's TOML examples changed: update this test"
    cases = {
        "top_and_runs": blocks[0] + "\n" + blocks[1],
        "trip": blocks[2],
        "hvac": blocks[3],
        "trip_notes": blocks[4],
    }
    for name, toml in cases.items():
        path = tmp_path / f"{name}.toml"
        path.write_text(toml, encoding="utf-8")
        sc = load_scenario(path)
        assert len(sc.runs) == 1, name
    assert "[[variations]]" in blocks[5]

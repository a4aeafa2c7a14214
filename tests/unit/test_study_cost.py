"""A study's total work is capped like a run's (issue 16, item 3): evsim.runs.cost.check_study_work.

Each case is costed in-process by the preflight ``evsim validate`` runs, with a
small limit set by ``EVSIM_STUDY_MAX_STEPS``, against hand counts of the corpus
cycle (``cycles/ok.csv``: 4 samples, so 3 steps and 83.3 m a lap).
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from evsim.errors import InputError, ScenarioError
from evsim.inputs.scenario import load_scenario
from evsim.runs.cost import STUDY_MAX_STEPS, STUDY_STEPS_ENV
from evsim.runs.runner import preflight

CORPUS = Path(__file__).resolve().parents[1] / "data" / "bad_inputs"

STUDY = """
[scenario]
name = "study_cost"

[vehicle]
preset = "../vehicles/ok_map.toml"

[stop]
{stop}

[[runs]]
id = "base"
cycle = "../cycles/ok.csv"

[[studies]]
name = "sweep"
kind = "oat"
runs = ["base"]

[[studies.parameters]]
path = "vehicle.mass_kg"
values = [900.0, 1000.0, 1100.0]
"""
#: an oat study of 3 values on one parameter: 3 variants + the base + 4 derived (elasticity
#: pair, low, high) per parameter
VARIANTS = 3 + 1 + 4


@pytest.fixture
def root(tmp_path: Path) -> Path:
    for sub in ("vehicles", "maps", "cycles"):
        shutil.copytree(CORPUS / sub, tmp_path / sub)
    (tmp_path / "scenarios").mkdir()
    return tmp_path


def _scenario(root: Path, stop: str) -> Path:
    path = root / "scenarios" / "s.toml"
    path.write_text(STUDY.format(stop=stop), encoding="utf-8")
    return path


def test_a_distance_stop_costs_every_lap_of_every_variant(
    root: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # 1 km at 83.33 m a lap: 12 laps of 3 steps, each variant run by the engine
    sc = load_scenario(_scenario(root, "distance_km = 1.0"))
    work = VARIANTS * 12 * 3  # 288
    monkeypatch.setenv(STUDY_STEPS_ENV, str(work))
    preflight(sc)  # at the limit: allowed
    monkeypatch.setenv(STUDY_STEPS_ENV, str(work - 1))
    with pytest.raises(
        ScenarioError, match=r"studies\[0\]: this study needs about 288 engine steps"
    ):
        preflight(sc)


def test_a_soc_stop_the_batch_solves_costs_one_lap_a_variant(
    root: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    sc = load_scenario(_scenario(root, "soc = [0.2]"))
    work = VARIANTS * 3  # one lap of 3 steps each: the batch's lap solution
    monkeypatch.setenv(STUDY_STEPS_ENV, str(work))
    preflight(sc)
    monkeypatch.setenv(STUDY_STEPS_ENV, str(work - 1))
    with pytest.raises(ScenarioError, match=r"8 variants x base: 3 steps \(one lap\)"):
        preflight(sc)


@pytest.mark.parametrize("value", ["abc", "0", "-5", "nan", "inf"])
def test_a_limit_that_is_not_a_positive_number_is_an_input_error(
    root: Path, monkeypatch: pytest.MonkeyPatch, value: str
) -> None:
    sc = load_scenario(_scenario(root, "distance_km = 1.0"))
    monkeypatch.setenv(STUDY_STEPS_ENV, value)
    with pytest.raises(InputError, match="not a positive number of steps"):
        preflight(sc)


def test_the_bundled_studies_are_within_the_default_limit(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(STUDY_STEPS_ENV, raising=False)
    assert STUDY_MAX_STEPS == 1e10
    scenarios = Path(__file__).resolve().parents[2] / "scenarios"
    for name in ("study_grid_nedc", "study_oat_e2o", "study_random_e2o"):
        preflight(load_scenario(scenarios / f"{name}.toml"))

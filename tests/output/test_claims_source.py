"""Claims carry whose they are (issue 14.9): the paper's statements apart from evsim's inferences.

The calibrated preset prints one failing claim: which Japanese cycle the paper ran.
The paper never names its cycle; the claim is evsim's inference, so it must not
be counted as a claim of the paper.
"""

from __future__ import annotations

import dataclasses

from evsim.output.report import report_context
from evsim.runs.claims import SOURCES
from evsim.runs.results import ScenarioResult

#: The claim fields results.json had before ``source``, in their order (unchanged).
FIELDS = ["claim", "paper", "evsim", "criterion", "holds"]


def test_every_claim_says_whose_it_is(paper_result: ScenarioResult) -> None:
    claims = paper_result.claims
    assert claims is not None
    assert len(claims) == 9  # PAPER.md's 8 claims + 1 inference
    for c in claims:
        assert list(c) == [*FIELDS, "source"]  # the old keys first, as they were
        assert c["source"] in SOURCES
    evsim = [c["claim"] for c in claims if c["source"] == "evsim"]
    assert len(evsim) == 1
    assert "Japanese" in evsim[0]
    assert "JC08" in evsim[0]


def _failing_inference(sr: ScenarioResult) -> ScenarioResult:
    """The paper result as the calibrated preset gives it: the inference fails."""
    claims = [{**c, "holds": False} if c["source"] == "evsim" else dict(c) for c in sr.claims or []]
    return dataclasses.replace(sr, claims=claims)


def test_the_report_counts_them_apart(paper_result: ScenarioResult) -> None:
    sr = _failing_inference(paper_result)
    n_paper = sum(c["source"] == "paper" for c in sr.claims or [])
    held = sum(c["holds"] is True for c in sr.claims or [] if c["source"] == "paper")
    ctx = report_context(sr)
    texts = [f["text"] for f in ctx["findings"]]
    paper_line = next(t for t in texts if t.startswith("Claims of the paper"))
    assert paper_line == f"Claims of the paper: {held} of {n_paper} hold."
    assert held == n_paper == 8  # the physical default holds every claim of the paper
    evsim_line = next(t for t in texts if t.startswith("evsim's inferences"))
    assert evsim_line.startswith("evsim's inferences: 0 of 1 hold; failing: The paper's")
    assert ctx["claims"]["paper_count"] == "8 of 8 hold"
    assert ctx["claims"]["evsim_count"] == "0 of 1 hold"
    assert [c["holds"]["text"] for c in ctx["claims"]["evsim"]] == ["fails"]

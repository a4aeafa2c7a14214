"""Fuzzing the CLI: mutated scenario, vehicle, cycle and map files and environment variables.

Each example starts from the valid base of the bad-input corpus
(``tests/data/bad_inputs``: ``scenarios/ok.toml`` on ``vehicles/ok_map.toml``
with ``maps/ok.csv`` and ``cycles/ok.csv``), breaks one to three things in it
(a TOML value replaced by a hostile literal, a line dropped or repeated, a CSV
cell replaced, a row dropped or repeated, a byte-order mark, an environment
variable) and runs ``evsim run``, ``evsim validate`` or ``evsim check`` on it in
this process (the kernel is compiled once, so an example takes well under a
second). The invariant is the CLI's contract: the exit status is 0 (a result)
or 2 (one input-error line on stderr), never 1 (an internal error), and nothing
hangs (an example over :data:`EXAMPLE_TIMEOUT_S` fails).

``EVSIM_DEBUG=1`` makes an internal error raise with its traceback instead of
returning 1, so a failure shows where it happened; hypothesis then shrinks it
to the smallest mutation that still fails. ``derandomize=True``: the same
examples every run (a fixed seed), 150 of them in well under a minute.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import signal
import tempfile
from collections.abc import Iterator
from pathlib import Path
from types import FrameType

import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, event, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from evsim.cli import main  # noqa: E402

CORPUS = Path(__file__).resolve().parents[1] / "data" / "bad_inputs"
EXAMPLE_TIMEOUT_S = 30.0

#: TOML values a user (or a hostile tester) might type in place of a number or string.
TOML_VALUES = (
    "0",
    "0.0",
    "-1.0",
    "1e-300",
    "1e300",
    "5e-324",
    "1e-320",
    "nan",
    "inf",
    "-inf",
    "9223372036854775807",
    '""',
    '"x"',
    '"../cycles/ok.csv"',
    '"/etc/passwd"',
    '"\u0661\u0662"',
    "[]",
    "[1.0, 2.0]",
    "{}",
    "true",
    "[[[[[[[[1]]]]]]]]",
)
#: What a stop may be set to (the [stop] table of the base holds distance_km = 1.0).
STOPS = (
    "time_s = 1e-9",
    "time_s = 1e300",
    "distance_km = 1e-12",
    "distance_km = 1e12",
    "laps = 0",
    "laps = 1e9",
    "soc = [1.0]",
    "soc = [0.99999999]",
    "soc = [0.2, 0.0]",
)
#: CSV cells for cycles and maps.
CELLS = (
    "0",
    "-1",
    "1e300",
    "1e-9",
    "1e-320",
    "nan",
    "inf",
    "",
    "\u0661",
    "\uff11",
    "1_0",
    "0x10",
    " 5 ",
    '"5"',
    "5;5",
    "1.0000000001",
    "200",
    "54000",
)
#: Environment variables evsim reads, with hostile values.
ENV = {
    "EVSIM_WORKERS": ("abc", "0", "-1", "1", "99999", "", "1.5"),
    "EVSIM_MEMORY_BUDGET_GB": ("abc", "0", "-1", "1e-12", "nan", "inf", "1e300"),
    "EVSIM_DASK_SCHEDULER": ("", "nonsense", "tcp://"),
}
FILES = {
    "scenario": "scenarios/ok.toml",
    "vehicle": "vehicles/ok_map.toml",
    "map": "maps/ok.csv",
    "cycle": "cycles/ok.csv",
}


class Hang(BaseException):
    """Raised by the alarm: a BaseException, so that no ``except Exception`` swallows it."""


@contextlib.contextmanager
def deadline(seconds: float) -> Iterator[None]:
    def ring(signum: int, frame: FrameType | None) -> None:
        raise Hang(f"evsim took longer than {seconds:g} s")

    old = signal.signal(signal.SIGALRM, ring)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


@contextlib.contextmanager
def environment(values: dict[str, str]) -> Iterator[None]:
    saved = {k: os.environ.get(k) for k in [*values, "EVSIM_DEBUG"]}
    os.environ.update(values)
    os.environ["EVSIM_DEBUG"] = "1"
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


# --------------------------------------------------------------------------- mutations

_ASSIGN = re.compile(r"^(\s*[A-Za-z_][\w.]*\s*=\s*)(.+)$")


@st.composite
def toml_mutation(draw: st.DrawFn, text: str) -> str:
    lines = text.splitlines()
    assigns = [i for i, line in enumerate(lines) if _ASSIGN.match(line)]
    kind = draw(st.sampled_from(["value", "value", "value", "drop", "repeat", "unknown"]))
    i = draw(st.sampled_from(assigns))
    if kind == "value":
        m = _ASSIGN.match(lines[i])
        assert m is not None
        lines[i] = m.group(1) + draw(st.sampled_from(TOML_VALUES))
    elif kind == "drop":
        del lines[i]
    elif kind == "repeat":
        lines.insert(i, lines[i])
    else:
        lines.insert(i, "colour = 1")
    return "\n".join(lines) + "\n"


@st.composite
def csv_mutation(draw: st.DrawFn, text: str) -> str:
    lines = text.splitlines()
    data = [i for i, line in enumerate(lines) if line and not line.startswith("#")][1:]
    kind = draw(st.sampled_from(["cell", "cell", "cell", "drop", "repeat", "bom", "crlf"]))
    i = draw(st.sampled_from(data))
    if kind == "cell":
        cells = lines[i].split(",")
        j = draw(st.integers(0, len(cells) - 1))
        cells[j] = draw(st.sampled_from(CELLS))
        lines[i] = ",".join(cells)
    elif kind == "drop":
        del lines[i]
    elif kind == "repeat":
        lines.insert(i, lines[i])
    elif kind == "bom":
        return "\ufeff" + "\n".join(lines) + "\n"
    else:
        return "\r\n".join(lines) + "\r\n"
    return "\n".join(lines) + "\n"


@st.composite
def case(draw: st.DrawFn) -> tuple[dict[str, str], dict[str, str], tuple[str, ...]]:
    """(file -> new text, environment, argv) of one example."""
    texts = {k: (CORPUS / rel).read_text(encoding="utf-8") for k, rel in FILES.items()}
    changed: dict[str, str] = {}
    for target in draw(st.lists(st.sampled_from(sorted(FILES)), min_size=1, max_size=3)):
        text = changed.get(target, texts[target])
        if target in ("scenario", "vehicle"):
            changed[target] = draw(toml_mutation(text))
        else:
            changed[target] = draw(csv_mutation(text))
    if draw(st.booleans()):
        stop = draw(st.sampled_from(STOPS))
        changed["scenario"] = changed.get("scenario", texts["scenario"]).replace(
            "distance_km = 1.0", stop, 1
        )
    env = draw(
        st.dictionaries(st.sampled_from(sorted(ENV)), st.just(""), max_size=1).flatmap(
            lambda d: st.fixed_dictionaries({k: st.sampled_from(ENV[k]) for k in d})
        )
    )
    command = draw(st.sampled_from(["run", "run", "run", "validate", "check"]))
    if command == "run":
        argv: tuple[str, ...] = (
            "run",
            FILES["scenario"],
            "--out",
            "out",
            "-q",
            "--no-rrd",
            "--no-pdf",
            "--no-html",
        )
    elif command == "validate":
        argv = ("validate", FILES[draw(st.sampled_from(["scenario", "vehicle"]))])
    else:
        argv = ("check", "--vehicle", FILES["vehicle"])
    return changed, env, argv


# --------------------------------------------------------------------------- the test


@settings(
    max_examples=150,
    derandomize=True,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(case())
def test_no_input_is_an_internal_error_or_a_hang(
    example: tuple[dict[str, str], dict[str, str], tuple[str, ...]],
) -> None:
    changed, env, argv = example
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        for sub in ("scenarios", "vehicles", "maps", "cycles"):
            (root / sub).mkdir()
        for rel in FILES.values():
            shutil.copy(CORPUS / rel, root / rel)
        for target, text in changed.items():
            (root / FILES[target]).write_text(text, encoding="utf-8")
        cwd = os.getcwd()
        os.chdir(root)
        try:
            with environment(env), deadline(EXAMPLE_TIMEOUT_S):
                status = main(list(argv))
        finally:
            os.chdir(cwd)
    event(f"{argv[0]}: exit {status}")  # --hypothesis-show-statistics: both kinds occur
    assert status in (0, 2), f"exit {status} for {argv} with {env} and {sorted(changed)}"

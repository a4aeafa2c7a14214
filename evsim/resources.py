"""Locate the data evsim ships: bundled vehicles, motor maps, cycles, scenarios.

In a wheel, ``cycles/`` and ``scenarios/`` are copied to ``evsim/_bundled/``
(see ``pyproject.toml``); in a source checkout they are the top-level folders.
"""

from __future__ import annotations

from pathlib import Path

_PACKAGE = Path(__file__).resolve().parent


def data_dir(kind: str) -> Path:
    """Folder of bundled data of ``kind``: ``vehicles``, ``motors``, ``cycles`` or ``scenarios``."""
    if kind in ("vehicles", "motors"):
        return _PACKAGE / "data" / kind
    if kind in ("cycles", "scenarios"):
        bundled = _PACKAGE / "_bundled" / kind
        if bundled.is_dir():
            return bundled
        checkout = _PACKAGE.parent / kind
        if checkout.is_dir():
            return checkout
        raise FileNotFoundError(
            f"bundled {kind} folder missing: looked in {bundled} and {checkout}"
        )
    raise ValueError(f"unknown data kind {kind!r}")

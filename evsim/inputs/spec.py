"""A small declarative schema: one description of a file format serves three uses.

* validation at load time, with one-line errors that name the file, the key
  path, the value given and what is valid (and "did you mean" for typos);
* defaults filled in, so the rest of evsim reads plain, complete dicts;
* a JSON Schema (``evsim schema``) that editors use for completion.
"""

from __future__ import annotations

import copy
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from evsim.errors import InputError, ScenarioError, did_you_mean

REQUIRED: Any = object()
_INDEX = re.compile(r"\[\d+\]")  # the "[0]" of "runs[0].events"

#: The deepest nesting of tables and arrays a file of ours may have. evsim's own
#: formats nest 4 deep at most (``runs[0].events[0].set``); a limit far above that
#: turns a hostile file (3000 ``[`` in a row) into one input error instead of a
#: RecursionError in the parser or in the checks that walk the result.
MAX_NESTING = 32


#: Longest run id, scenario name or study name [bytes of UTF-8]: each names an output file
#: or folder (``timeseries/<run>.parquet``, a variation's ``<run>_at_<path>=<value>``,
#: ``reports/<name>/``, ``studies/<name>_residuals.parquet``), which must fit a file
#: name's 255 bytes with its suffixes.
MAX_NAME_CHARS = 100

_QUOTABLE = re.compile(r"[A-Za-z0-9_.+\- ]{0,40}")


def quotable(cells: list[str]) -> bool:
    """True when header cells look like column names or numbers, safe to quote in an error.

    A file that is not of evsim's formats (``/etc/shadow`` named as a cycle) must
    not have its first line echoed into an error message: such a header is named
    with the header expected, without its content.
    """
    return bool(cells) and all(_QUOTABLE.fullmatch(c) for c in cells)


def nesting_depth(value: Any) -> int:
    """How deep tables and arrays nest in ``value`` (a scalar is 0), without recursion."""
    deepest = 0
    stack: list[tuple[Any, int]] = [(value, 0)]
    while stack:
        v, d = stack.pop()
        if isinstance(v, dict):
            items: Any = v.values()
        elif isinstance(v, list):
            items = v
        else:
            continue
        deepest = max(deepest, d + 1)
        if d + 1 > MAX_NESTING:  # deep enough to refuse: stop walking
            return deepest
        stack.extend((x, d + 1) for x in items)
    return deepest


def resolve_path(
    path: Path,
    *,
    error: type[InputError] = ScenarioError,
    file: str | None = None,
    key: str | None = None,
    expected: str = "an existing file",
) -> Path:
    """``path.resolve()``, with a symbolic-link loop as one input error naming the path.

    ``Path.resolve`` raises RuntimeError on a loop (``a -> b -> a``); a file a user
    names is input, so that is an :class:`~evsim.errors.InputError` (``error``) that
    names the file the scenario gave (``file``/``key``: where it was named).
    """
    try:
        return path.resolve()
    except (RuntimeError, OSError) as e:
        reason = "a symbolic link loop" if isinstance(e, RuntimeError) else e.strerror or str(e)
        raise error(
            f"{os.path.abspath(path)}: cannot be resolved ({reason})",
            file=file,
            key=key,
            expected=expected,
        ) from None


@dataclass(frozen=True)
class Node:
    doc: str = ""
    default: Any = REQUIRED

    def check(self, value: Any, path: str, file: str) -> Any:  # pragma: no cover - abstract
        raise NotImplementedError

    def json_schema(self) -> dict[str, Any]:  # pragma: no cover - abstract
        raise NotImplementedError


def _fail(
    file: str, path: str, value: Any, expected: str, message: str | None = None
) -> ScenarioError:
    return ScenarioError(
        message, file=file, key=path, value=value, expected=expected, has_value=True
    )


@dataclass(frozen=True)
class Num(Node):
    """A number with a unit and bounds; ``integer`` demands a whole number."""

    unit: str = "-"
    minimum: float | None = None
    maximum: float | None = None
    exclusive_minimum: bool = False
    exclusive_maximum: bool = False
    integer: bool = False
    allow_inf: bool = False

    def describe(self) -> str:
        kind = "an integer" if self.integer else "a number"
        lo = hi = ""
        if self.minimum is not None:
            lo = f"{'>' if self.exclusive_minimum else '>='} {self.minimum:g}"
        if self.maximum is not None:
            hi = f"{'<' if self.exclusive_maximum else '<='} {self.maximum:g}"
        bounds = " and ".join(b for b in (lo, hi) if b)
        unit = f" [{self.unit}]" if self.unit not in ("-", "") else ""
        return f"{kind}{unit}" + (f" {bounds}" if bounds else "")

    def check(self, value: Any, path: str, file: str) -> Any:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise _fail(file, path, value, self.describe())
        if self.integer and not (isinstance(value, int) or float(value).is_integer()):
            raise _fail(file, path, value, self.describe())
        x = float(value)
        if math.isnan(x) or (math.isinf(x) and not self.allow_inf):
            raise _fail(file, path, value, self.describe() + " (finite)")
        if self.minimum is not None and (
            x < self.minimum or (self.exclusive_minimum and x == self.minimum)
        ):
            raise _fail(file, path, value, self.describe())
        if self.maximum is not None and (
            x > self.maximum or (self.exclusive_maximum and x == self.maximum)
        ):
            raise _fail(file, path, value, self.describe())
        return int(x) if self.integer else x

    def json_schema(self) -> dict[str, Any]:
        s: dict[str, Any] = {"type": "integer" if self.integer else "number"}
        if self.minimum is not None:
            s["exclusiveMinimum" if self.exclusive_minimum else "minimum"] = self.minimum
        if self.maximum is not None:
            s["exclusiveMaximum" if self.exclusive_maximum else "maximum"] = self.maximum
        desc = self.doc + (f" [{self.unit}]" if self.unit not in ("-", "") else "")
        if desc:
            s["description"] = desc
        if (
            self.default is not REQUIRED
            and self.default is not None
            and not (isinstance(self.default, float) and math.isinf(self.default))
        ):
            s["default"] = self.default
        return s


@dataclass(frozen=True)
class Str(Node):
    choices: tuple[str, ...] | None = None
    #: The string names a file or folder: a NUL character, which no path can hold
    #: (the operating system's calls end a path there), is refused here, at its key.
    path: bool = False
    #: Longest string accepted [bytes of UTF-8] (None: any): a name that names an
    #: output file or folder must fit a file name (255 bytes) with its suffixes.
    max_chars: int | None = None
    #: A regular expression the whole string must match, and what it means (the error's
    #: "expected"): an address, say.
    pattern: str | None = None
    pattern_doc: str = ""

    def check(self, value: Any, path: str, file: str) -> Any:
        if not isinstance(value, str):
            raise _fail(
                file,
                path,
                value,
                "a string" + (f": one of {', '.join(self.choices)}" if self.choices else ""),
            )
        size = len(value.encode("utf-8", "surrogatepass"))
        if self.max_chars is not None and size > self.max_chars:  # a file name counts bytes
            raise _fail(
                file,
                path,
                value,
                f"at most {self.max_chars} bytes of UTF-8, {self.max_chars} ASCII characters "
                "(it names output files)",
                f"{len(value)} characters, {size} bytes of UTF-8",
            )
        if self.path and "\x00" in value:
            raise _fail(
                file,
                path,
                value,
                "a file name or path without NUL characters",
                "a path cannot hold a NUL character",
            )
        if self.choices is not None and value not in self.choices:
            hint = did_you_mean(value, self.choices)
            raise _fail(file, path, value, f"one of {', '.join(self.choices)}{hint}")
        if self.pattern is not None and re.fullmatch(self.pattern, value) is None:
            raise _fail(file, path, value, self.pattern_doc or f"a string matching {self.pattern}")
        return value

    def json_schema(self) -> dict[str, Any]:
        s: dict[str, Any] = {"type": "string"}
        if self.choices:
            s["enum"] = list(self.choices)
        if self.max_chars is not None:
            s["maxLength"] = self.max_chars
        if self.pattern is not None:
            s["pattern"] = f"^(?:{self.pattern})$"
        if self.doc:
            s["description"] = self.doc
        if self.default not in (REQUIRED, None):
            s["default"] = self.default
        return s


@dataclass(frozen=True)
class Bool(Node):
    def check(self, value: Any, path: str, file: str) -> Any:
        if not isinstance(value, bool):
            raise _fail(file, path, value, "true or false")
        return value

    def json_schema(self) -> dict[str, Any]:
        s: dict[str, Any] = {"type": "boolean"}
        if self.doc:
            s["description"] = self.doc
        if self.default not in (REQUIRED, None):
            s["default"] = self.default
        return s


@dataclass(frozen=True)
class List(Node):
    item: Node = field(default_factory=Node)
    min_items: int = 0
    max_items: int | None = None

    def check(self, value: Any, path: str, file: str) -> Any:
        if not isinstance(value, list):
            expected = _kind(self)
            if isinstance(self.item, Table):  # name the TOML form: [[runs]], [[runs.events]]
                toml_name = _INDEX.sub("", path)
                expected = f"an array of tables ([[{toml_name}]] sections)"
            raise _fail(file, path, value, expected)
        if len(value) < self.min_items:
            raise _fail(file, path, value, f"a list of at least {self.min_items} item(s)")
        if self.max_items is not None and len(value) > self.max_items:
            raise _fail(
                file,
                path,
                value,
                f"a list of at most {self.max_items} item(s)",
                f"a list of {len(value)} items",
            )
        return [self.item.check(v, f"{path}[{i}]", file) for i, v in enumerate(value)]

    def json_schema(self) -> dict[str, Any]:
        s: dict[str, Any] = {"type": "array", "items": self.item.json_schema()}
        if self.min_items:
            s["minItems"] = self.min_items
        if self.max_items is not None:
            s["maxItems"] = self.max_items
        if self.doc:
            s["description"] = self.doc
        return s


@dataclass(frozen=True)
class AnyOf(Node):
    """The first alternative that accepts the value wins (e.g. a number or a list)."""

    options: tuple[Node, ...] = ()
    expected: str = ""

    def check(self, value: Any, path: str, file: str) -> Any:
        for opt in self.options:
            try:
                return opt.check(value, path, file)
            except ScenarioError:
                continue
        raise _fail(file, path, value, self.expected or " or ".join(_kind(o) for o in self.options))

    def json_schema(self) -> dict[str, Any]:
        s: dict[str, Any] = {"anyOf": [o.json_schema() for o in self.options]}
        if self.doc:
            s["description"] = self.doc
        return s


@dataclass(frozen=True)
class Table(Node):
    """A TOML table with known keys. ``values`` admits any key (a map) checked by that node."""

    fields: dict[str, Node] = field(default_factory=dict)
    values: Node | None = None
    key_pattern: str | None = None

    def check(self, value: Any, path: str, file: str) -> Any:
        where = path or "(top level)"
        if not isinstance(value, dict):
            raise _fail(file, where, value, "a table")
        out: dict[str, Any] = {}
        for key, v in value.items():
            sub = f"{path}.{key}" if path else key
            if key in self.fields:
                out[key] = self.fields[key].check(v, sub, file)
            elif self.values is not None:
                if self.key_pattern is not None and not re.fullmatch(self.key_pattern, key):
                    raise ScenarioError(
                        f"key {key!r} is not valid",
                        file=file,
                        key=sub,
                        expected=f"a key matching {self.key_pattern}",
                    )
                out[key] = self.values.check(v, sub, file)
            else:
                hint = did_you_mean(key, self.fields)
                valid = ", ".join(self.fields) or "no keys"
                raise ScenarioError(
                    f"unknown key {key!r}{hint}", file=file, key=sub, expected=f"one of: {valid}"
                )
        for key, node in self.fields.items():
            if key in out:
                continue
            sub = f"{path}.{key}" if path else key
            if isinstance(node, Table) and node.default is REQUIRED:
                # a table that is absent is an empty table: its own required keys still apply
                out[key] = node.check({}, sub, file)
            elif node.default is REQUIRED:
                raise ScenarioError(
                    "missing required key", file=file, key=sub, expected=_kind(node)
                )
            else:
                out[key] = copy.deepcopy(node.default)
        return out

    def json_schema(self) -> dict[str, Any]:
        s: dict[str, Any] = {
            "type": "object",
            "properties": {k: n.json_schema() for k, n in self.fields.items()},
        }
        req = [
            k for k, n in self.fields.items() if n.default is REQUIRED and not isinstance(n, Table)
        ]
        if req:
            s["required"] = req
        if self.values is not None:
            if self.key_pattern:
                s["patternProperties"] = {f"^{self.key_pattern}$": self.values.json_schema()}
                s["additionalProperties"] = False
            else:
                s["additionalProperties"] = self.values.json_schema()
        else:
            s["additionalProperties"] = False
        if self.doc:
            s["description"] = self.doc
        return s


def _kind(node: Node) -> str:
    if isinstance(node, Num):
        return node.describe()
    if isinstance(node, Str):
        return "a string" + (f" (one of {', '.join(node.choices)})" if node.choices else "")
    if isinstance(node, Bool):
        return "true or false"
    if isinstance(node, List):
        if isinstance(node.item, Table):
            return "an array of tables ([[...]] sections)"
        return f"a list of {_plural(node.item)}"
    if isinstance(node, Table):
        return "a table"
    if isinstance(node, AnyOf):
        return node.expected or " or ".join(_kind(o) for o in node.options)
    return "a value"


def _plural(node: Node) -> str:
    """``_kind`` for the items of a list: "numbers >= 0", "strings (one of a, b)"."""
    if isinstance(node, Num):
        text = node.describe()
        kind = "an integer" if node.integer else "a number"
        return ("integers" if node.integer else "numbers") + text[len(kind) :]
    if isinstance(node, Str):
        return "strings" + (f" (one of {', '.join(node.choices)})" if node.choices else "")
    if isinstance(node, Table):
        return "tables"
    return "values like " + _kind(node)


def flatten(table: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested dict -> ``{"a.b": value}``; lists and scalars are leaves."""
    out: dict[str, Any] = {}
    for k, v in table.items():
        p = f"{prefix}.{k}" if prefix else k
        if isinstance(v, dict):
            out.update(flatten(v, p))
        else:
            out[p] = v
    return out

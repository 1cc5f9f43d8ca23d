"""Write ``docs/configuration.md``: every option of a run, generated from the dataclasses.

The tree of :class:`twinslam.compare.config.RunConfig` is walked recursively
(:func:`dataclasses.fields`, :func:`typing.get_type_hints`); every leaf option becomes one row
``section.field | type | default | description``.  The default is the one a plain
``RunConfig()`` has (a section whose default is ``null`` is off; its fields show the defaults
they take when the section is given).  The description is taken from the docstring of the
dataclass that owns the field: the bullet ``- ``name``: text`` that names it (also
``- ``a`` / ``b``: text`` and patterns such as ``batch_*``), else the sentence of the docstring
that mentions ````name````; where the docstring says nothing of a field, the cell stays empty.

Usage::

    python tools/config_doc.py           # writes docs/configuration.md
    python tools/config_doc.py --check   # exit 1 if docs/configuration.md is not current
"""

from __future__ import annotations

import argparse
import dataclasses
import enum
import fnmatch
import inspect
import math
import re
import sys
import types
import typing
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
OUTPUT = ROOT / "docs" / "configuration.md"

HEADER = """\
# Configuration reference

Every option of a run, generated from the configuration dataclasses by
`python tools/config_doc.py` (do not edit by hand; `python tools/config_doc.py --check` fails
when this file is not current).  A run's effective configuration is saved as `config.yaml` in
its result folder, and `twinslam run --config FILE` reads such a file back.  Files use the ROS 2
parameter layout, node `twinslam`; a field left out keeps its default, and an unknown or
mistyped field is an error naming the file and the field:

```yaml
twinslam:
  ros__parameters:
    source: {world: landmark_field}
    sensor: lidar
    association: {policy: mahalanobis}
    seed: 3
```

Defaults are those of a plain `RunConfig()`.  A section whose default is `null` is off until it
is given; its fields then take the defaults listed under it.  Descriptions are quoted from the
docstring of the dataclass that owns the field; an empty cell means that docstring does not
describe the field.
"""


@dataclass(frozen=True)
class Row:
    path: str
    type: str
    default: str
    description: str


@dataclass(frozen=True)
class Section:
    path: str
    cls: type
    rows: tuple[Row, ...]


# --------------------------------------------------------------------------------------------
# types and values
# --------------------------------------------------------------------------------------------


def _dataclass_of(tp: Any) -> type | None:
    """The dataclass ``tp`` is, or that ``tp | None`` wraps; else ``None``."""
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        return tp
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        found = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(found) == 1:
            return _dataclass_of(found[0])
    return None


def type_name(tp: Any) -> str:
    """A type as a reader of a YAML file sees it."""
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        return " | ".join(type_name(a) for a in args)
    if origin is typing.Literal:
        return " | ".join(f'"{a}"' if isinstance(a, str) else repr(a) for a in args)
    if origin in (tuple, list):
        if origin is tuple and args and args[-1] is not Ellipsis:
            return "[" + ", ".join(type_name(a) for a in args) + "]"
        item = type_name(args[0]) if args else "any"
        return f"list of ({item})" if " | " in item else f"list of {item}"
    if tp is type(None):
        return "null"
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        return " | ".join(f'"{m.value}"' for m in tp)
    if getattr(tp, "__name__", None) == "Pose2":
        return "[x, y, theta]"
    return str(getattr(tp, "__name__", tp))


def value_text(value: Any) -> str:
    """A default as it would be written in the YAML file."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, enum.Enum):
        return value_text(value.value)
    if isinstance(value, float):
        if math.isinf(value):
            return ".inf" if value > 0 else "-.inf"
        return repr(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(value_text(v) for v in value) + "]"
    if hasattr(value, "x") and hasattr(value, "theta"):  # Pose2
        return value_text([value.x, value.y, value.theta])
    return str(value)


# --------------------------------------------------------------------------------------------
# descriptions from docstrings
# --------------------------------------------------------------------------------------------

_LITERAL = re.compile(r"``([^`]+)``")
_ROLE = re.compile(r":(?:class|meth|func|mod|attr|data|exc):`~?([^`]+)`")


def _markdown(text: str) -> str:
    """reStructuredText inline markup as Markdown, on one line, safe in a table cell."""
    text = _ROLE.sub(r"`\1`", text)
    text = _LITERAL.sub(r"`\1`", text)
    text = re.sub(r"\*\*([^*]+)\*\*", r"**\1**", text)
    text = " ".join(text.split())
    return text.replace("|", "\\|")


def _blocks(doc: str) -> Iterator[tuple[bool, str]]:
    """The docstring's bullets ``(True, text)`` and paragraphs ``(False, text)``."""
    current: list[str] = []
    bullet = False
    for line in doc.splitlines():
        stripped = line.strip()
        starts_bullet = stripped.startswith("- ")
        if not stripped or starts_bullet:
            if current:
                yield bullet, " ".join(" ".join(current).split())
            current, bullet = [], starts_bullet
            if starts_bullet:
                current = [stripped[2:]]
            continue
        current.append(stripped)
    if current:
        yield bullet, " ".join(" ".join(current).split())


def _head(text: str) -> str:
    """The part of a bullet before the colon that ends its names (outside ``literals``)."""
    depth = 0
    i = 0
    while i < len(text):
        if text.startswith("``", i):
            end = text.find("``", i + 2)
            if end < 0:
                break
            i = end + 2
            continue
        ch = text[i]
        if ch == "(":
            depth += 1
        elif ch == ")":
            depth = max(0, depth - 1)
        elif ch == ":" and depth == 0:
            return text[:i]
        i += 1
    return ""


def _names_in(head: str) -> list[str]:
    """Field names or patterns a bullet's head lists: ``a``, ``a = 16``, ``batch_*``,
    ``..._suffix``."""
    out = []
    for literal in _LITERAL.findall(head):
        m = re.match(r"[A-Za-z_.*][A-Za-z0-9_.*]*", literal.strip())
        if m:
            out.append(m.group(0).replace("...", "*"))
    return out


def _sentences(text: str) -> list[str]:
    """Sentences and top-level ``;`` clauses of a paragraph."""
    parts: list[str] = []
    depth, start, i = 0, 0, 0
    while i < len(text):
        ch = text[i]
        if ch == "(":
            depth += 1
        elif ch == ")":
            depth = max(0, depth - 1)
        elif depth == 0 and ch in ".;" and text[i + 1 : i + 2] == " ":
            nxt = text[i + 2 : i + 3]
            if ch == ";" or nxt.isupper() or nxt == "`":
                parts.append(text[start : i + 1].strip())
                start = i + 2
        i += 1
    parts.append(text[start:].strip())
    return [p for p in parts if p]


def _defines(text: str, name: str) -> bool:
    """Whether ``text`` defines ``name`` the way a bullet does: ````name````: ..."""
    return re.search(rf"``{re.escape(name)}``:", text) is not None


def _mentions(text: str, name: str, *, word: bool) -> bool:
    """Whether a literal of ``text`` is ````name```` (or, with ``word``, holds it as a word)."""
    if not word:
        return f"``{name}``" in text
    pattern = re.compile(rf"(?<![A-Za-z0-9_]){re.escape(name)}(?![A-Za-z0-9_])")
    return any(pattern.search(lit) for lit in _LITERAL.findall(text))


def _specificity(pattern: str) -> int:
    return len(pattern.replace("*", ""))


def descriptions(cls: type, names: list[str]) -> dict[str, str]:
    """Each field's description from ``cls``'s docstring ('' where it says nothing).

    In order: the bullet that names the field at its head, or defines it as ````name````: inside;
    the sentence that mentions ````name````; the most specific bullet pattern (``batch_*``); the
    sentence whose literal holds the name as a word (````d2 < name````)."""
    doc = inspect.cleandoc(cls.__doc__ or "")
    exact: dict[str, str] = {}
    patterns: list[tuple[str, str]] = []
    sentences: list[str] = []
    for is_bullet, text in _blocks(doc):
        sentences.extend(_sentences(text))
        head = _head(text) if is_bullet else ""
        listed = _names_in(head) if head else []
        if not listed:
            continue
        body = text[len(head) + 1 :].strip()
        inner = [n for n in names if n not in listed and _defines(body, n)]
        whole = len(listed) > 1 or "(" in head or "=" in head or bool(inner)
        described = text if whole else body
        for name in listed + inner:
            if "*" in name:
                patterns.append((name, described))
            else:
                exact.setdefault(name, described)
    patterns.sort(key=lambda item: -_specificity(item[0]))
    out: dict[str, str] = {}
    for name in names:
        found = exact.get(name)
        if found is None:
            found = next((s for s in sentences if _mentions(s, name, word=False)), None)
        if found is None:
            found = next((d for p, d in patterns if fnmatch.fnmatchcase(name, p)), None)
        if found is None:
            found = next((s for s in sentences if _mentions(s, name, word=True)), None)
        out[name] = _markdown((found or "").rstrip(";"))
    return out


# --------------------------------------------------------------------------------------------
# the walk
# --------------------------------------------------------------------------------------------


def _default_of(f: dataclasses.Field[Any]) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return dataclasses.MISSING


def _instance(cls: type) -> Any:
    """A default instance of ``cls``, or ``None`` where it has required fields."""
    try:
        return cls()
    except Exception:
        return None


def sections(cls: type, instance: Any, path: str = "") -> Iterator[Section]:
    """The section at ``path`` (dataclass ``cls`` with values from ``instance``) and every
    section below it, depth first."""
    hints = typing.get_type_hints(cls)
    fields = [f for f in dataclasses.fields(cls) if f.init]
    notes = descriptions(cls, [f.name for f in fields])
    rows: list[Row] = []
    below: list[tuple[str, type, Any]] = []
    for f in fields:
        tp = hints[f.name]
        where = f"{path}.{f.name}" if path else f.name
        value = getattr(instance, f.name) if instance is not None else _default_of(f)
        sub = _dataclass_of(tp)
        if sub is not None:
            if value is None:
                rows.append(Row(where, type_name(tp), "null", notes[f.name]))
                value = _instance(sub)
            below.append((where, sub, value))
            continue
        default = "(required)" if value is dataclasses.MISSING else value_text(value)
        rows.append(Row(where, type_name(tp), default, notes[f.name]))
    yield Section(path, cls, tuple(rows))
    for where, sub, value in below:
        yield from sections(sub, value, where)


def _summary(cls: type) -> str:
    doc = inspect.cleandoc(cls.__doc__ or "")
    first = doc.split("\n\n", 1)[0]
    return _markdown(first)


def render() -> str:
    """The text of ``docs/configuration.md``."""
    from twinslam.compare.config import RunConfig

    out = [HEADER]
    for section in sections(RunConfig, RunConfig()):
        if not section.rows:
            continue
        title = f"`{section.path}`" if section.path else "Top level"
        out.append(f"## {title} ({section.cls.__name__})\n")
        summary = _summary(section.cls)
        if summary:
            out.append(f"{summary}\n")
        out.append("| option | type | default | description |")
        out.append("|---|---|---|---|")
        for r in section.rows:
            kind = r.type.replace("|", "\\|")
            out.append(f"| `{r.path}` | {kind} | `{r.default}` | {r.description} |")
        out.append("")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Generate docs/configuration.md.")
    parser.add_argument(
        "--check", action="store_true", help="exit 1 if the file is not current; write nothing"
    )
    parser.add_argument("--out", type=Path, default=OUTPUT, help="output file")
    a = parser.parse_args(argv)
    text = render()
    if a.check:
        current = a.out.read_text(encoding="utf-8") if a.out.exists() else None
        if current != text:
            print(f"{a.out} is not current: run python tools/config_doc.py", file=sys.stderr)
            return 1
        print(f"{a.out} is current")
        return 0
    a.out.write_text(text, encoding="utf-8")
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Typed input tables (pydantic 2) and their problems in the lab's words, one line per key.

Every input file (bench, protocol, actuator) is validated by a model built from :class:`Table`:
unknown keys are errors, values are strict (``"1500"`` is not a number, ``true`` is not 1),
numbers are finite. :func:`problem_lines` turns a ``ValidationError`` into ``table.key: message``
lines, so a file with three mistakes reports three lines, each naming its key.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Annotated, Any, Iterable

from pydantic import AfterValidator, BaseModel, BeforeValidator, ConfigDict, Field, ValidationError

__all__ = ["Table", "Finite", "Positive", "NonNegative", "Whole", "Name", "problem_lines", "message"]


class Table(BaseModel):
    """One TOML table: every key known, every value of its declared type."""

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


def _no_bool_or_text(v: Any) -> Any:
    if isinstance(v, (bool, str)):
        raise ValueError(f"expected a number, got {v!r}")
    return v


Finite = Annotated[float, Field(allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False)]
# a count: 10 or 10.0 (TOML writes 1e6 as a float), never 2.5, "10" or true
Whole = Annotated[int, BeforeValidator(_no_bool_or_text), Field(strict=False)]
def control_characters(text: str, allowed: str = "") -> str | None:
    """Why ``text`` cannot be stored as a name (a NUL or another control character), or None."""
    bad = sorted({c for c in text if (ord(c) < 32 or ord(c) == 127) and c not in allowed})
    return f"control character(s) {', '.join(repr(c) for c in bad)} not allowed" if bad else None


def _printable(text: str) -> str:
    if (why := control_characters(text)) is not None:
        raise ValueError(why)
    return text


Name = Annotated[str, Field(min_length=1), AfterValidator(_printable)]  # no NUL: HDF5 strings cannot hold one


def message(e: dict[str, Any], known: Iterable[str] | None = None) -> str:
    """One pydantic error as the lab says it."""
    t, got, ctx = e["type"], e.get("input"), e.get("ctx") or {}
    if t == "extra_forbidden":
        return "unknown key" + (f" (known: {', '.join(known)})" if known else "")
    if t == "missing":
        return "missing"
    if t in ("float_type", "int_type", "float_parsing", "int_parsing"):
        return f"expected a number, got {got!r}"
    if t == "finite_number":
        return f"must be finite, got {got!r}"
    if t == "int_from_float":
        return f"must be a whole number, got {got!r}"
    if t in ("greater_than", "greater_than_equal", "less_than", "less_than_equal"):
        op = {"greater_than": ">", "greater_than_equal": ">=", "less_than": "<", "less_than_equal": "<="}[t]
        bound = next(iter(ctx.values()))
        return f"must be {op} {bound:g}, got {got!r}"
    if t == "literal_error":
        return f"{got!r} is not one of {ctx.get('expected')}"
    if t == "string_type":
        return f"expected a string, got {got!r}"
    if t == "bool_type":
        return f"expected true or false, got {got!r}"
    if t == "list_type":
        return f"expected a list, got {got!r}"
    if t in ("too_short", "too_long"):
        return f"expected {'at least' if t == 'too_short' else 'at most'} {ctx.get('min_length', ctx.get('max_length'))} " \
               f"entries, got {ctx.get('actual_length')}"
    if t in ("model_type", "dict_type", "model_attributes_type"):
        return "must be a table"
    if t == "string_pattern_mismatch":
        return f"{got!r} does not match {ctx.get('pattern')}"
    if t == "value_error":
        return str(ctx.get("error", e["msg"]))
    return f"{e['msg']} (got {got!r})"


def _fields_at(model: type[BaseModel], loc: list[str]) -> list[str] | None:
    """The known keys of the table at ``loc`` (None where a union or list makes that ambiguous)."""
    for part in loc:
        info = model.model_fields.get(part)
        ann = getattr(info, "annotation", None) if info is not None else None
        if not (isinstance(ann, type) and issubclass(ann, BaseModel)):
            return None
        model = ann
    return list(model.model_fields)


def problem_lines(exc: ValidationError, model: type[BaseModel], prefix: str = "",
                  tags: Iterable[str] = ()) -> list[str]:
    """``prefix.table.key: message`` for every error; ``tags`` (a union's tags) are left out of the path.

    A top-level key of a file is a table: ``[name]: unknown table`` / ``[name]: missing table``.
    """
    tags = set(tags)
    out = []
    for e in exc.errors():
        loc = [str(p) if not isinstance(p, int) else f"[{p}]" for p in e["loc"]]
        loc = [p for p in loc if p not in tags]
        if not prefix and len(loc) == 1 and e["type"] in ("extra_forbidden", "missing"):
            what = "unknown table" if e["type"] == "extra_forbidden" else "missing table"
            out.append(f"[{loc[0]}]: {what}" + (f" (known: {', '.join(model.model_fields)})"
                                               if e["type"] == "extra_forbidden" else ""))
            continue
        if e["type"] == "union_tag_invalid":  # a table's tag (kind, mode) names no known shape
            key = str(e["ctx"]["discriminator"]).strip("'()")
            out.append(f"{'.'.join(([prefix] if prefix else []) + loc + [key])}: {e['ctx']['tag']!r} is not one of "
                       f"{e['ctx']['expected_tags']}")
            continue
        known = _fields_at(model, loc[:-1]) if e["type"] == "extra_forbidden" else None
        where = ".".join(([prefix] if prefix else []) + loc).replace(".[", "[") or prefix or "(file)"
        out.append(f"{where}: {message(e, known)}")
    return out


MAX_INPUT_BYTES = 1_000_000  # an input file larger than this is not a bench, protocol or actuator


def read_input(path: Path) -> str:
    """An input file's text, refused past :data:`MAX_INPUT_BYTES` (``lab run /dev/zero`` must not read
    forever) and when it is not UTF-8; raises OSError with the reason."""
    with open(path, "rb") as f:
        data = f.read(MAX_INPUT_BYTES + 1)
    if len(data) > MAX_INPUT_BYTES:
        raise OSError(f"larger than {MAX_INPUT_BYTES // 1000} kB: not an input file")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise OSError(f"not UTF-8 text ({exc.reason} at byte {exc.start})") from None


def parse_toml(text: str) -> dict:
    """``tomllib.loads``, with tables nested too deeply for the parser a TOML error like any other."""
    try:
        return tomllib.loads(text)
    except RecursionError:
        raise tomllib.TOMLDecodeError("tables or arrays nested too deeply") from None

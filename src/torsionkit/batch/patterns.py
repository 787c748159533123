"""Output patterns of a batch: one output name per input, from ``{stem}``, ``{name}``, ...

One spelling of the rules for the Python functions (``each=True``) and the
command line: the fields, the pattern a batch of several inputs needs, and
no two inputs written to one name.
"""

from __future__ import annotations

import os
import string
from pathlib import Path

from torsionkit.errors import InputError

__all__ = ["PATTERN_FIELDS", "output_fields", "output_names", "pattern_fields"]

#: Fields of an output pattern: the input's stem and name, its index in the
#: batch (from 0), the record's number in its file (from 1; 1 for a file
#: that is not a molecule file) and its title (the stem for such a file).
PATTERN_FIELDS = ("stem", "name", "index", "record", "title")

# A title in a file name keeps letters, digits and these; others become "_".
_NAME_PUNCTUATION = frozenset("._+-")
# Longest title kept in a file name (most file systems allow 255 bytes a name).
_TITLE_LENGTH = 100
# Names Windows reserves for devices, in any case and with any extension.
_RESERVED = frozenset(
    ["con", "prn", "aux", "nul"] + [f"{d}{i}" for d in ("com", "lpt") for i in range(1, 10)]
)


def pattern_fields(pattern, name: str = "output") -> set[str]:
    """The ``{field}`` names in `pattern`.

    Raises
    ------
    InputError
        If `pattern` is not a valid format string (an unmatched brace).
    """
    pattern = os.fspath(pattern)
    try:
        return {f for _, f, _, _ in string.Formatter().parse(pattern) if f is not None}
    except ValueError as exc:
        raise InputError(f"{name} {pattern!r}: {exc}") from None


def output_fields(pattern, name: str = "output") -> set[str]:
    """The :data:`PATTERN_FIELDS` in an output name: empty for a plain name.

    A brace that opens no field is part of a plain name (``out{.csv``), as a
    single run writes it; in a name that also holds a field
    (``out_{stem}_{x.csv``) it is a typo.

    Raises
    ------
    InputError
        If `pattern` holds a field and an unmatched brace.
    """
    try:
        return pattern_fields(pattern, name) & set(PATTERN_FIELDS)
    except InputError:
        if any("{" + field + "}" in os.fspath(pattern) for field in PATTERN_FIELDS):
            raise
        return set()


def output_names(
    pattern,
    inputs: list,
    name: str = "output",
    *,
    records: list | None = None,
    titles: list | None = None,
    labels: list | None = None,
    kept: tuple = (),
) -> list[str]:
    """The output of each input: `pattern` with its fields filled.

    Parameters
    ----------
    pattern : str or path-like
        E.g. ``"out/{stem}.dcd"``; a plain name only for one input.
    inputs : list of path-like
        The batch's inputs, in order.
    name : str
        The option or argument named in messages.
    records : list of (int or None), optional
        Each input's record number in its file (``{record}``); None is 1.
    titles : list of (str or None), optional
        Each input's record title (``{title}``: characters other than
        letters, digits and ``._+-`` as ``_``, at most 100 of them, a name
        Windows reserves with ``_`` added); None or empty: the stem.
    labels : list of str, optional
        How messages name each input (default its path).
    kept : tuple of str
        Further fields left as written, for the caller to fill (``{chain}``).

    Raises
    ------
    InputError
        For an unknown field, a pattern without a field for several inputs,
        or two inputs that would be written to one name.
    """
    pattern = os.fspath(pattern)
    fields = pattern_fields(pattern, name)
    unknown = sorted(fields - set(PATTERN_FIELDS) - set(kept))
    if unknown:
        raise InputError(
            f"{name} {pattern!r}: unknown field {{{unknown[0]}}}; use {{stem}}, {{name}}, "
            "{index}, {record} or {title}"
        )
    records = [None] * len(inputs) if records is None else records
    titles = [None] * len(inputs) if titles is None else titles
    if len(inputs) > 1 and not fields & set(PATTERN_FIELDS):
        field = "index" if records[0] is not None else "stem"
        raise InputError(
            f"{name} {pattern!r} would be written by each of the {len(inputs)} inputs: make it "
            f"a pattern such as 'out_{{{field}}}{Path(pattern).suffix}'"
        )
    labels = [os.fspath(p) for p in inputs] if labels is None else labels
    names, seen = [], {}
    rows = zip(inputs, records, titles, labels, strict=True)
    for i, (path, record, title, label) in enumerate(rows):
        out = pattern.format(
            stem=Path(path).stem,
            name=Path(path).name,
            index=i,
            record=1 if record is None else record,
            title=_file_safe(title) or Path(path).stem,
            **{k: "{" + k + "}" for k in kept},
        )
        if out in seen:
            raise InputError(
                f"{name} {pattern!r} names {out} for both {seen[out]} and {label}: "
                "add {index} to the pattern"
            )
        seen[out] = label
        names.append(out)
    return names


def _file_safe(title: str | None) -> str:
    """`title` for a file name: unsafe characters as "_", no leading dot; "" for None."""
    text = (title or "").strip()
    safe = "".join(c if c.isalnum() or c in _NAME_PUNCTUATION else "_" for c in text)
    safe = safe.lstrip(".")[:_TITLE_LENGTH]
    if safe.split(".")[0].lower() in _RESERVED:
        safe = safe + "_"
    return safe

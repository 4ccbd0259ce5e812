"""A reader for the small YAML subset that camera files of other tools use (ROS camera_info, Kalibr camchains).

sightline has no YAML dependency; the files it reads from ROS and Kalibr use only block mappings
(``key: value``, nesting by indentation), block sequences (``- item``), flow sequences
(``[1.0, 2.0]``, nested), plain, single- and double-quoted scalars and ``#`` comments. This module
parses exactly that subset and raises :class:`sightline.errors.FileFormatError` (with the line
number) on anything else (anchors, tags, multi-line strings, flow mappings, several documents).

Scalars are typed as YAML 1.2's core schema does: integers, floats (``1e-5`` too, and ``.inf``,
``.nan``), ``true``/``false``, ``null``/``~``; anything else is a string.
"""

from __future__ import annotations

import re

from sightline.errors import FileFormatError

_INT = re.compile(r"^[-+]?[0-9]+$")
_FLOAT = re.compile(r"^[-+]?(\.[0-9]+|[0-9]+(\.[0-9]*)?)([eE][-+]?[0-9]+)?$")
_SPECIAL = {"true": True, "false": False, "True": True, "False": False, "null": None, "~": None, "Null": None,
            ".inf": float("inf"), "+.inf": float("inf"), "-.inf": float("-inf"), ".nan": float("nan"),
            ".NaN": float("nan"), ".Inf": float("inf"), "-.Inf": float("-inf")}


class _Error(Exception):
    pass


def _strip_comment(line: str) -> str:
    out, quote = [], None
    for i, ch in enumerate(line):
        if quote:
            if ch == quote:
                quote = None
        elif ch in "'\"":
            quote = ch
        elif ch == "#" and (i == 0 or line[i - 1] in " \t"):
            break
        out.append(ch)
    return "".join(out).rstrip()


def scalar(text: str):
    """The value of a plain or quoted YAML scalar.

    Parameters
    ----------
    text : str
        The scalar as written (no comment).

    Returns
    -------
    int, float, bool, None or str
    """
    t = text.strip()
    if len(t) >= 2 and t[0] == t[-1] and t[0] in "'\"":
        body = t[1:-1]
        if t[0] == "'":
            return body.replace("''", "'")
        return body.encode("utf-8").decode("unicode_escape") if "\\" in body else body
    if t in _SPECIAL:
        return _SPECIAL[t]
    if _INT.match(t):
        return int(t)
    if _FLOAT.match(t):
        return float(t)
    if t[:1] in "&*!|>{@`%":
        raise _Error(f"unsupported YAML construct {t[:20]!r}")
    return t


def _flow(text: str, i: int = 0):
    """Parse a flow sequence starting at text[i] == '['; returns (list, index after ']')."""
    assert text[i] == "["
    i += 1
    items, buf, quote = [], "", None
    while i < len(text):
        ch = text[i]
        if quote:
            buf += ch
            if ch == quote:
                quote = None
        elif ch in "'\"":
            quote = ch
            buf += ch
        elif ch == "[":
            sub, i = _flow(text, i)
            items.append(sub)
            buf = None
            continue
        elif ch in ",]":
            if buf is not None and buf.strip():
                items.append(scalar(buf))
            elif buf is not None and ch == ",":
                raise _Error("empty item in a flow sequence")
            buf = ""
            if ch == "]":
                return items, i + 1
        elif ch == "{":
            raise _Error("flow mappings {...} are not supported")
        else:
            if buf is None:
                if ch.strip():
                    raise _Error("text after a nested flow sequence")
            else:
                buf += ch
        i += 1
    raise _Error("unterminated flow sequence '['")


def _value(text: str):
    t = text.strip()
    if t.startswith("["):
        v, end = _flow(t)
        if t[end:].strip():
            raise _Error(f"text after a flow sequence: {t[end:].strip()!r}")
        return v
    return scalar(t)


def _split_key(content: str):
    """(key, rest) of ``key: rest``, or None if the line is not a mapping entry."""
    if content[:1] in "'\"":
        q = content[0]
        end = content.find(q, 1)
        if end > 0 and content[end + 1:end + 2] == ":" and content[end + 2:end + 3] in ("", " ", "\t"):
            return content[1:end], content[end + 2:]
        return None
    m = re.match(r"^([^\s:\[\]{},#][^:#]*?)\s*:(\s|$)", content)
    if not m:
        return None
    return m.group(1), content[m.end():]


def loads(text: str, where: str = "<yaml>"):
    """Parse a document of the supported subset.

    Parameters
    ----------
    text : str
        The YAML text.
    where : str
        The file name for messages.

    Returns
    -------
    dict, list or scalar
        The document.

    Raises
    ------
    FileFormatError
        The text is outside the subset or malformed; the message names the line.
    """
    lines = []
    for n, raw in enumerate(text.splitlines(), 1):
        if raw.startswith("%") or raw.strip() == "---":       # directives, document start
            continue
        if "\t" in raw[:len(raw) - len(raw.lstrip())]:
            raise FileFormatError(f"{where}: line {n}: tabs may not indent YAML")
        s = _strip_comment(raw)
        if s.strip() in ("", "..."):
            continue
        lines.append((n, len(s) - len(s.lstrip(" ")), s.strip()))
    if not lines:
        return None
    pos = [0]

    def block(indent):
        n, ind, content = lines[pos[0]]
        if content.startswith("- ") or content == "-":
            return seq(ind)
        return mapping(ind)

    def nested(parent_indent, rest, n, allow_seq_same=False):
        if rest.strip():
            if rest.strip()[:1] in "|>":
                raise _Error("block scalars (| or >) are not supported")
            return _value(rest)
        if pos[0] < len(lines):
            _, ind, content = lines[pos[0]]
            if ind > parent_indent or (allow_seq_same and ind == parent_indent and content.startswith("-")):
                return block(ind)
        return None

    def mapping(indent):
        out = {}
        while pos[0] < len(lines):
            n, ind, content = lines[pos[0]]
            if ind < indent:
                break
            if ind > indent:
                raise _Error(f"line {n}: unexpected indentation")
            kv = _split_key(content)
            if kv is None:
                raise _Error(f"line {n}: expected 'key: value', got {content[:40]!r}")
            key, rest = kv
            if key in out:
                raise _Error(f"line {n}: key {key!r} repeats")
            pos[0] += 1
            try:
                out[key] = nested(ind, rest, n, allow_seq_same=True)
            except _Error as exc:
                raise _Error(str(exc) if str(exc).startswith("line ") else f"line {n}: {exc}") from None
        return out

    def seq(indent):
        out = []
        while pos[0] < len(lines):
            n, ind, content = lines[pos[0]]
            if ind < indent or not (content.startswith("- ") or content == "-"):
                if ind > indent:
                    raise _Error(f"line {n}: unexpected indentation")
                break
            if ind > indent:
                raise _Error(f"line {n}: unexpected indentation")
            rest = content[1:].lstrip()
            pos[0] += 1
            kv = _split_key(rest) if rest and rest[0] not in "[" else None
            if kv is not None:                      # "- key: value" starts a mapping item
                sub_indent = ind + (len(content) - len(rest))
                lines.insert(pos[0], (n, sub_indent, rest))
                out.append(mapping(sub_indent))
            else:
                try:
                    out.append(nested(ind, rest, n))
                except _Error as exc:
                    raise _Error(str(exc) if str(exc).startswith("line ") else f"line {n}: {exc}") from None
        return out

    try:
        doc = block(lines[0][1])
        if pos[0] < len(lines):
            raise _Error(f"line {lines[pos[0]][0]}: unexpected text {lines[pos[0]][2][:40]!r}")
    except _Error as exc:
        raise FileFormatError(f"{where}: not a YAML file sightline reads ({exc})") from None
    return doc

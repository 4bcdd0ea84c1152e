"""Escaping functions, one per sink: the only way a string from a mission file (a name, a
description, the file's own name) reaches generated C, XML, a path or a message.

A mission's names are checked once, where the file is read, against one rule
(:func:`sloshgen.validate.name`); free text (descriptions, the configuration file's name) is
not restricted at all. Either way, whatever reaches a sink goes through the function made for
it, so a rule relaxed tomorrow cannot open a hole:

* :func:`c_comment`: text inside a C block comment: it can neither end the comment (``*/``) nor
  open a nested one (``/*``, which gcc's -Wcomment warns about);
* :func:`c_string`: a C string literal, quotes included: only printable ASCII survives as
  itself, everything else is an octal escape, ``?`` is escaped against trigraphs;
* :func:`line_comment`: one ``#`` comment line of a Makefile, CMake or Python file: no newline,
  no trailing backslash (make continues a comment over it);
* :func:`xml_attr`, :func:`xml_comment`: an XML attribute value (the quotes and ``&<>``
  as references) and the inside of an XML comment (no ``--``, not ending in ``-``); characters
  XML 1.0 forbids even as references are replaced;
* :func:`path_component`: one file or directory name: never ``.``, ``..``, empty, a leading dot
  or dash, a separator, NUL, or more than :data:`MAX_COMPONENT` bytes;
* :func:`shown`: a string echoed in an error line, at most :data:`MAX_SHOWN` characters;
  :func:`message`: a whole error line, one line of at most :data:`MAX_MESSAGE` characters.
"""

from __future__ import annotations

import hashlib
import re

#: Characters of a value echoed in a message (``shown``): an error line stays one short line.
MAX_SHOWN = 60

#: Characters of one error line (:func:`message`): a refusal is read, not scrolled.
MAX_MESSAGE = 400

#: Bytes of a path component made by :func:`path_component` (file systems allow 255).
MAX_COMPONENT = 96

_PRINTABLE = re.compile(r"[^\x20-\x7e]")
# XML 1.0's Char production without the C0 controls other than tab, newline, carriage return
_XML_BAD = re.compile("[^\t\n\r\x20-\ud7ff\ue000-\ufffd\U00010000-\U0010ffff]")


def _visible(text: str) -> str:
    """``text`` with every character outside printable ASCII written as ``\\xNN`` / ``\\uNNNN``:
    one line, nothing a terminal or a compiler reads as control."""
    def esc(m: re.Match) -> str:
        c = ord(m.group(0))
        return f"\\x{c:02x}" if c < 0x100 else (f"\\u{c:04x}" if c < 0x10000 else f"\\U{c:08x}")
    return _PRINTABLE.sub(esc, text)


def c_comment(text: str) -> str:
    """``text`` safe inside ``/* ... */``: one line of printable ASCII, ``*/`` and ``/*`` broken
    apart so the comment neither ends nor nests."""
    out = _visible(text)
    while "*/" in out or "/*" in out:
        out = out.replace("*/", "*\\/").replace("/*", "/\\*")
    return out


def c_string(text: str) -> str:
    """``text`` as a C string literal with its quotes; it compiles to the same bytes (UTF-8)."""
    out = []
    for b in text.encode("utf-8"):
        ch = chr(b)
        if ch in '"\\':
            out.append("\\" + ch)
        elif ch == "?":  # "??/" is a trigraph in -std=c99
            out.append("\\?")
        elif 0x20 <= b <= 0x7E:
            out.append(ch)
        else:
            out.append(f"\\{b:03o}")  # three octal digits: never swallows a following digit
    return '"' + "".join(out) + '"'


def line_comment(text: str) -> str:
    """``text`` safe as the body of one ``#`` comment line (Makefile, CMake, Python)."""
    out = _visible(text)
    return out[:-1] + "\\x5c" if out.endswith("\\") else out


def _xml_chars(text: str) -> str:
    return _XML_BAD.sub("\ufffd", text)


def xml_attr(text: str) -> str:
    """``text`` as the value of a double- or single-quoted XML attribute (without the quotes);
    a newline or tab is kept as a character reference (an attribute would normalise it away)."""
    out = _xml_chars(text).replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
    out = out.replace('"', "&quot;").replace("'", "&apos;")
    return out.replace("\t", "&#9;").replace("\n", "&#10;").replace("\r", "&#13;")


def xml_comment(text: str) -> str:
    """``text`` safe inside ``<!-- ... -->``: no ``--`` and no final ``-``."""
    out = _xml_chars(text)
    while "--" in out:
        out = out.replace("--", "- -")
    return out + " " if out.endswith("-") else out


def path_component(text: str) -> str:
    """``text`` as one file or directory name. Letters, digits, ``_``, ``-``, ``.`` and ``+`` are
    kept; anything else (a separator, NUL, a space, a non-ASCII letter) becomes ``%XX``; a leading
    dot or dash is escaped the same way (no hidden file, no option); a name longer than
    :data:`MAX_COMPONENT` is cut and made unique by a digest of the whole."""
    raw = text.encode("utf-8")
    parts = [chr(b) if (chr(b).isascii() and (chr(b).isalnum() or chr(b) in "_-.+")) else f"%{b:02X}"
             for b in raw] or ["%00"]
    if parts[0] in ".-":
        parts[0] = f"%{ord(parts[0]):02X}"
    if sum(map(len, parts)) <= MAX_COMPONENT:
        return "".join(parts)
    digest = "~" + hashlib.sha256(raw).hexdigest()[:12]
    out = ""
    for p in parts:  # cut between escapes, never inside one
        if len(out) + len(p) > MAX_COMPONENT - len(digest):
            break
        out += p
    return out + digest


def shown(text, limit: int = MAX_SHOWN) -> str:
    """``text`` as a message echoes it: ``repr``-quoted, one line, at most ``limit`` characters
    (the middle elided, so both ends of a long name stay recognisable); a boolean as the mission
    file spells it (TOML's ``true``, not Python's ``True``)."""
    if isinstance(text, bool):
        text = "true" if text else "false"
    r = repr(str(text))
    if len(r) <= limit:
        return r
    keep = max(8, (limit - 5) // 2)
    return f"{r[:keep]}...{r[-keep:]} ({len(str(text))} characters)"


def message(text) -> str:
    """An error message as the terminal gets it: one line (control characters made visible), at
    most :data:`MAX_MESSAGE` characters with the middle elided: the field at its start and the
    advice at its end both stay."""
    out = _visible(" ".join(str(text).splitlines()))
    if len(out) <= MAX_MESSAGE:
        return out
    keep = (MAX_MESSAGE - 5) // 2
    return out[:keep] + " ... " + out[-keep:]

"""The one jinja2 environment of every template sloshgen renders (report, C, build files, drivers,
benchmark harnesses).

``StrictUndefined``: a name missing from the context is an error, never an empty string in
generated C. Trailing newlines are kept and nothing is escaped or trimmed, so a template's text is
the output's text. Templates hold no logic beyond loops over the plain context dict they get.
"""

from __future__ import annotations

from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import jinja2


@cache
def environment(directory: Path) -> jinja2.Environment:
    """The environment that loads templates from ``directory`` (jinja2 imported here: a warm
    command that finds everything cached renders nothing)."""
    import jinja2

    return jinja2.Environment(loader=jinja2.FileSystemLoader(str(directory)),
                              undefined=jinja2.StrictUndefined, keep_trailing_newline=True,
                              autoescape=False, trim_blocks=False, lstrip_blocks=False)

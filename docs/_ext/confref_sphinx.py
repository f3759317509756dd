"""The Sphinx side of :mod:`confref`: write the generated reference when the build starts."""

from pathlib import Path

import confref


def _write(app) -> None:
    confref.write_reference(Path(app.srcdir) / "_generated")


def setup(app):
    app.connect("builder-inited", _write)
    return {"parallel_read_safe": True, "parallel_write_safe": True}

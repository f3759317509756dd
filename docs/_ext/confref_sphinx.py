"""The Sphinx side of :mod:`confref`: write the generated reference when the build starts,
each study's section with the gallery's figures of its runs (the gallery is drawn first)."""

from pathlib import Path

import confref
import gallery


def _write(app) -> None:
    out = Path(app.srcdir) / "_generated"
    confref.write_reference(out, figures=gallery.study_figures(out))


def setup(app):
    app.connect("builder-inited", _write)
    return {"parallel_read_safe": True, "parallel_write_safe": True}

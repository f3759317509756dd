"""The Sphinx side of :mod:`gallery`: draw the gallery when the build starts."""

from pathlib import Path

from sphinx.util import logging

import gallery

log = logging.getLogger(__name__)


def _write(app) -> None:
    gallery.write_gallery(Path(app.srcdir) / "_generated", workers=2)
    log.info("gallery: figures in _generated/%s", gallery.FIGURE_DIR)


def setup(app):
    # Before the CLI reference (priority 500), whose study sections show these figures.
    app.connect("builder-inited", _write, priority=400)
    return {"parallel_read_safe": True, "parallel_write_safe": True}

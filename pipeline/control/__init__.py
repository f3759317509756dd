"""Control: feedback designs as plug-ins, one module per design under
:mod:`pipeline.control.designs` (found by :func:`pipeline.control.designs.registry`), and
what they share in :mod:`pipeline.control.base` (the
:class:`~pipeline.control.base.FeedbackLaw` every design returns)."""

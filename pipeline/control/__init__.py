"""Control: full-state-feedback designs (``dlqr``, ``place``, ``lqr``, ``energy_lqr``, ``none``)
as a table of design functions returning a :class:`~pipeline.control.designs.FeedbackLaw`."""

"""Study: one configuration built into a model, controller and loop (:mod:`~pipeline.study.build`),
simulated and accounted (:mod:`~pipeline.study.result`). Nothing here touches the file system."""

"""The configuration, below the front ends that compose it: where it is (the packaged
``conf/`` and the user's folders), its typed schemas registered with Hydra's
ConfigStore, and a composition whose errors are one line. The command line
(:mod:`pipeline.cli`) and the notebook API (:mod:`pipeline.api`) both compose through it."""

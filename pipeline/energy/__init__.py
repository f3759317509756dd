"""Energy: the exact ledger of a simulated loop.

The interval integrator (Gramians of every power), the crossing search and gross split
(supplied and absorbed energy), the ledger itself and the whole-transient allocation over
initial conditions; :class:`pipeline.energy.loop_energy.LoopEnergy` owns what all of them
derive from one loop. See "How the ledger is exact" in docs/concepts.md."""

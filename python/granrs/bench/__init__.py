"""Benchmarks: ``python -m granrs bench engine|accuracy``.

- `engine` (``bench engine``): cost per particle-step of the bench piles, the
  neighbour-list builds, and the thread-count check; `skips`, part of it: what
  each work-saving skip saves;
- `accuracy` (``bench accuracy``): time against accuracy for each knob.

The bench scenes (`base_pile`, `tiled`, `lattice_pile`, `elastic_gas`) are importable from here
for scripts that time or fingerprint the engine.
"""

from .engine import base_pile, bench_engine, elastic_gas, lattice_pile, machine, mechanical_energy, tiled

__all__ = ["base_pile", "bench_engine", "elastic_gas", "lattice_pile", "machine", "mechanical_energy", "tiled"]

"""The world server: one process simulating every robot body with pymunk.

Public surface:

* :class:`World` (in :mod:`world_server.physics`): the sans-IO world, stepped
  at a fixed ``dt``, fed commands, body requests and faults.
* :func:`run_world` (in :mod:`world_server.server`): the real process driver
  over Zenoh.
* :func:`run_world_bench` (in :mod:`world_server.bench`): real-time factor
  without network.

See ``docs/world.md`` for the step order, sensing, faults and what is rejected.
"""

from .physics import BodyRejected, Counters, World

__all__ = ["BodyRejected", "Counters", "World", "run_world", "run_world_bench"]


def __getattr__(name: str):  # lazy: importing the world must not import zenoh
    if name == "run_world":
        from .server import run_world

        return run_world
    if name == "run_world_bench":
        from .bench import run_world_bench

        return run_world_bench
    raise AttributeError(name)

"""Shipping a compiled library to worker processes that have no compiler and no shared cache.

The client of a sweep compiles the model's library once; :class:`LibraryShipment` carries its
bytes, and each worker loads it once (:func:`~hybridform.simulation._engine.adopt_library`): as
a Dask ``WorkerPlugin`` (:func:`ship_to_dask`, also for workers that join later) or as the
initializer of a process pool (:func:`install`).
"""

from __future__ import annotations

from dataclasses import dataclass

from hybridform.simulation import _engine as engine

__all__ = ["LibraryShipment", "ship_to_dask", "install", "PLUGIN_NAME"]

PLUGIN_NAME = "hybridform-library"


@dataclass(frozen=True)
class LibraryShipment:
    """A compiled library as bytes, with what a worker needs to load it as its engine."""

    structure: object
    key: str
    data: bytes
    toolchain: object

    @classmethod
    def of(cls, eng) -> LibraryShipment:
        return cls(structure=eng.structure, key=eng.key, data=eng.path.read_bytes(), toolchain=eng.toolchain)

    def install(self) -> None:
        engine.adopt_library(self.structure, self.key, self.data, self.toolchain)


def install(shipment: LibraryShipment) -> None:
    """Load ``shipment`` in this process (a process pool's initializer)."""
    shipment.install()


def _library_plugin(shipment: LibraryShipment):
    from distributed import WorkerPlugin

    class _LibraryPlugin(WorkerPlugin):
        """Loads the client's library into every worker, including workers that join later."""

        name = PLUGIN_NAME

        def __init__(self, shipment):
            self.shipment = shipment

        def setup(self, worker):
            self.shipment.install()

    return _LibraryPlugin(shipment)


def ship_to_dask(client, shipment: LibraryShipment) -> None:
    """Register the library with every current and future worker of ``client`` (a
    ``dask.distributed.Client``)."""
    client.register_plugin(_library_plugin(shipment), name=PLUGIN_NAME)

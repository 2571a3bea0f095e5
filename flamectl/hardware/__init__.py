"""Hardware abstraction: Protocols (``interfaces``), a lazy backend registry, sim and real backends."""

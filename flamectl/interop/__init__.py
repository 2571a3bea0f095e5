"""Interop with the tools of field robotics: MCAP files for Foxglove (``mcap_export``) built from
Foxglove's well-known message schemas (``foxglove``). Reads sessions and trial folders; imports
``mcap`` only inside the exporter's functions, so ``flamectl --help`` never loads it."""

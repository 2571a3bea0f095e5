"""On-disk formats: capture sessions, fits, calibration files, atomic writes."""

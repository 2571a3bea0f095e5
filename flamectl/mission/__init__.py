"""The weed-flaming mission: detection, approach, localisation, flame estimation, aiming, the
sighting burn, flaming, verification, the trial runner and trial folders (see docs/ARCHITECTURE.md).
"""

"""Pure arm kinematics (no SDK, no I/O): shared by the simulated and the real backends."""

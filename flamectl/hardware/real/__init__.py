"""Real hardware backends: Spot, Unitree Z1, serial relay boards, Lepton 3.5 (UVC), RealSense.

Each module imports its SDK only when its factory is called (see :mod:`flamectl.hardware.registry`);
importing this package pulls in nothing beyond the standard library.
"""

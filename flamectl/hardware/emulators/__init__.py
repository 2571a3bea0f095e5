"""Device emulators on pseudo-terminals: the most real stand-ins for serial hardware.

They open a real pty (``os.openpty``) whose slave path a backend opens with pyserial exactly as it
would open ``/dev/ttyUSB0``; the emulator implements the device's protocol and records every byte.
Used by the tests and by ``flamectl hw check`` demos.
"""

"""The control blocks of the closed loop, each a ``control.nlsys``, and their port helpers."""

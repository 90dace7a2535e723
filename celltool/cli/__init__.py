"""The ``celltool`` command line: one module per command, ``main.py`` is the app and error boundary."""

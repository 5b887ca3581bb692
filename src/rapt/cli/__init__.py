"""The ``rapt`` command line."""

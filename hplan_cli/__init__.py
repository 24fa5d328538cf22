"""The ``hplan`` command line."""

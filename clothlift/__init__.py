"""The ``clothlift`` command line (see `clothlift.cli`)."""

"""The service layer: the ``ccmpc`` command line (and, later, the REST service)."""

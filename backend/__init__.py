"""The service: the REST API, its job runner and workers, scheduled ingestion and the ``ccmpc``
command line; it joins ``solver`` and ``storage``."""

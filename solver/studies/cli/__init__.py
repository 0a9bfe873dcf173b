"""The ``ccmpc`` commands that drive only solver code (``backend.cli`` lists them with the service's
commands and imports each when it is used): the research commands (:mod:`.research`: simulate,
sweep, events, reproduce, montecarlo), ``limit`` (:mod:`.limit`), ``series`` (:mod:`.series`),
``network init`` and ``network check`` (:mod:`.network`), and what all commands share, the
service's included: option types and checks (:mod:`.options`).

Outside solver.studies they are reached through :mod:`solver.studies` (the commands as
``<name>_cmd``, since a room's export never takes a module's name). This package imports none of
its modules: a command imports only its own.
"""

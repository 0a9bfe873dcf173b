"""The plant side of live operations (``ccmpc gateway``): a process beside the service that reads
the tank levels from the plant's OPC UA server or MQTT broker and posts them as observations,
and every control step writes the settings in force to the outlets' setpoints and reports what
the actuators did. What it cannot send waits in a queue on disk; when the service cannot be
reached it holds the last settings until their ``valid_until`` and then writes the network's
safe rule by itself.

It talks to the service over the REST API only and imports nothing of the service: config
(:mod:`.config`), the disk queue (:mod:`.queue`), the REST client (:mod:`.service`), the
decision rules (:mod:`.rules`), the plant adapters (:mod:`.plant`, :mod:`.opcua`,
:mod:`.mqtt`) and the loop (:mod:`.loop`). docs/gateway.md is the reference.
"""

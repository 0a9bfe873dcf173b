"""``python -m backend.cli``: the ``ccmpc`` command."""

from backend.cli import main

main()

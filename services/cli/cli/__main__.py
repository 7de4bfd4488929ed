"""``python -m cli`` is the ``langnav`` command."""

from cli.main import main

main()

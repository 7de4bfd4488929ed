"""Run the access-control generator: ``python -m tooling.access generate`` or ``table``."""

from __future__ import annotations

from tooling.access.cli import main

if __name__ == "__main__":
    main()

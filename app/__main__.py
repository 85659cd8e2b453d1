"""``python -m app``: the ``fintwin`` command."""

from app.cli import main

if __name__ == "__main__":
    raise SystemExit(main())

"""``python -m mvpt``: the same as the ``mvpt`` command."""

from mvpt.cli import main

if __name__ == "__main__":
    main()

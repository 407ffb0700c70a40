"""``python -m wastegan_cli ...`` runs the ``wastegan`` command."""

from wastegan_cli.main import main

if __name__ == "__main__":
    main()

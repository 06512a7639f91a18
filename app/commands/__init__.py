"""One module per ``langnav`` subcommand; each exposes ``register(subparsers)``."""

"""Networking for HWROM: key expressions (pure) and the Zenoh transport (the one zenoh importer)."""

from .keys import Keys, check_ident

__all__ = ["Keys", "check_ident"]

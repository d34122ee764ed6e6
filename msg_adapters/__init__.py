"""msg_adapters package."""

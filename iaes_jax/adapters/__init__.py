"""Adapters to other libraries' interfaces (imported only on demand: they import brax)."""

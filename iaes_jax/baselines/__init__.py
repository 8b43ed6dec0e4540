"""Offline baselines: controllers optimised offline, evaluated with the online protocol (imports brax)."""

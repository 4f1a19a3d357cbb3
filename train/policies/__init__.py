"""Trained policies in other forms: the portable numpy export (``export``)."""
